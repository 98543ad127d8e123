// The ostensibly-implicit BVH (Chitalu, Dubach, Komura 2020, "Binary Ostensibly-Implicit Trees
// for Fast Collision Detection", CGF 39(2); research/algorithms.md section 4): boxes only, over
// the Morton-sorted primitives, built bottom-up. The index map (implicit index <-> memory
// index, children, parent, ranges of primitives) is in types.h, shared with the tests.
//
// Storage: 6 floats per real node (lo.xyz, hi.xyz), memory index oibvh_mem(i); no child
// references, no counts, no parent links. The sorted triangles (TriVerts) and the order are
// what the traversal already reads.
//
// Construction, as the reference code does it (section 4.3): launches of one work-item per
// real node of a level `bottom`; a work-group of G items (a power of two) then finishes the
// log2(G) levels above inside local memory, each parent by the work-item of its left-most
// bottom-level descendant, one barrier per level. The next launch starts one level above the
// top of the last. No atomics and no cross-group communication: every launch reads only what
// the previous launches wrote (the queue is in order).
//
// SAH cost of several leaf sizes in the same pass: the tree with leaf size 2^(s + c) is the
// tree with leaf size 2^s cut at level L - c (same boxes, same memory order, a prefix of the
// memory; clamped to the root). Each node carries one cost per candidate c: at the cut level
// area * primitives, above it area + (left + right), below it nothing; the root's costs divided
// by the root area are the SAH costs (cT = cI = 1, the convention of apetrei.cl).

// Surface area in units of the scene's largest extent, as box_area in apetrei.cl (the same
// formula and unit, so SAH costs compare across builders).
inline float oibvh_box_area(float3 lo, float3 hi, float scale) {
  const float3 e = fmax(hi - lo, (float3)(0.0f)) * scale;
  return 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x);
}

inline float oibvh_area_scale(__global const SceneBounds* bounds) {
  const float3 e = vload3(0, bounds->scene_hi) - vload3(0, bounds->scene_lo);
  const float m = fmax(fmax(e.x, e.y), e.z);
  const float s = m > 0.0f ? 1.0f / m : 1.0f;
  return isinf(s) ? FLT_MAX : s;
}

// The cut level of candidate c in a tree of leaf level L.
inline uint oibvh_cut(uint leaf_level, uint c) { return leaf_level >= c ? leaf_level - c : 0u; }

// Node at `level` with box area `area` over `prims` primitives, children's costs left, right.
inline OibvhCosts oibvh_costs(uint leaf_level, uint level, uint candidates, float area,
                              uint prims, const OibvhCosts* left, const OibvhCosts* right) {
  OibvhCosts out;
  for (uint c = 0; c < CLBVH_OIBVH_AUTO_CANDIDATES; ++c) {
    const uint cut = oibvh_cut(leaf_level, c);
    out.c[c] = c >= candidates ? 0.0f
               : level == cut  ? area * (float)prims
               : level < cut   ? area + (left->c[c] + right->c[c])
                               : 0.0f;
  }
  return out;
}

inline void oibvh_store_box(__global float* boxes, uint m, float3 lo, float3 hi) {
  vstore3(lo, 2 * (size_t)m, boxes);
  vstore3(hi, 2 * (size_t)m + 1, boxes);
}

// oibvh_build
// Index space: one work-item per node position p of level `bottom` of the tree `shape`
//   (oibvh_level_real(shape, bottom) of them, rounded up to the local size G, a power of two
//   with 2^steps <= G); work-items past the real count only take part in the barriers.
// In:  [0] shape, [1] bottom (<= L), [2] steps (levels above bottom finished here, <= bottom),
//      [3] candidates (1 .. CLBVH_OIBVH_AUTO_CANDIDATES cuts whose SAH cost is computed),
//      [4] order (the caller's triangle at each sorted position), [5] vertices, [6] triangles,
//      [7] bounds (the scene box: the unit of the areas), [8] costs_in (OibvhCosts per
//      position of level bottom + 1, from the previous launch; unused for bottom == L).
// Out: [9] boxes (6 floats per real node of levels bottom - steps .. bottom), [10] tris
//      (bottom == L only: the triangles' vertices in sorted order), [11] costs_out (OibvhCosts
//      per position of level bottom - steps; at the root the SAH costs, divided by the root
//      area, or the leaf count of a candidate where the root box has no area).
// Local: [12] G * 6 floats (boxes), [13] G OibvhCosts.
__kernel void oibvh_build(OibvhShape shape, uint bottom, uint steps, uint candidates,
                          __global const uint* order, __global const float* vertices,
                          __global const uint* triangles, __global const SceneBounds* bounds,
                          __global const OibvhCosts* costs_in, __global float* boxes,
                          __global TriVerts* tris, __global OibvhCosts* costs_out,
                          __local float* local_boxes, __local OibvhCosts* local_costs) {
  const uint lid = get_local_id(0);
  const uint p = get_global_id(0);
  const uint leaf_level = shape.leaf_level;
  const float scale = oibvh_area_scale(bounds);
  const OibvhCosts none = {{0.0f}};

  // The node of level `bottom`: from its primitives (a leaf) or its children's boxes.
  float3 lo = (float3)(INFINITY);
  float3 hi = (float3)(-INFINITY);
  OibvhCosts mine = none;
  if (p < oibvh_level_real(shape, bottom)) {
    const uint i = (1u << bottom) - 1u + p;
    const uint first = oibvh_first_prim(shape, i);
    const uint end = oibvh_end_prim(shape, i);
    if (bottom == leaf_level) {
      for (uint pos = first; pos < end; ++pos) {
        const uint3 t = vload3(order[pos], triangles);
        const float3 a = load_vertex(vertices, t.x);
        const float3 b = load_vertex(vertices, t.y);
        const float3 c = load_vertex(vertices, t.z);
        vstore3(a, 0, tris[pos].v);
        vstore3(b, 1, tris[pos].v);
        vstore3(c, 2, tris[pos].v);
        lo = fmin(lo, fmin(fmin(a, b), c));
        hi = fmax(hi, fmax(fmax(a, b), c));
      }
      mine = oibvh_costs(leaf_level, bottom, candidates, oibvh_box_area(lo, hi, scale),
                         end - first, &none, &none);
    } else {
      const uint child_level = bottom + 1u;
      const uint m0 = oibvh_mem(shape, oibvh_left(i));
      oibvh_load_box(boxes, m0, &lo, &hi);
      const OibvhCosts left = costs_in[2u * p];
      OibvhCosts right = none;
      if (2u * p + 1u < oibvh_level_real(shape, child_level)) {
        float3 rlo, rhi;
        oibvh_load_box(boxes, m0 + 1u, &rlo, &rhi);
        lo = fmin(lo, rlo);
        hi = fmax(hi, rhi);
        right = costs_in[2u * p + 1u];
      }
      mine = oibvh_costs(leaf_level, bottom, candidates, oibvh_box_area(lo, hi, scale),
                         end - first, &left, &right);
    }
    oibvh_store_box(boxes, oibvh_mem(shape, i), lo, hi);
  }
  vstore3(lo, 2 * lid, local_boxes);
  vstore3(hi, 2 * lid + 1, local_boxes);
  local_costs[lid] = mine;

  // The levels above, inside the group: at step s the parent of positions q*2^s .. of level
  // bottom - s is made by the work-item whose bottom position is q * 2^s. It reads its own
  // slot (the left child) and the slot 2^(s-1) further (the right child), written one step
  // before; no slot is written and read in the same step.
  for (uint step = 1; step <= steps; ++step) {
    barrier(CLK_LOCAL_MEM_FENCE);
    const uint level = bottom - step;
    const uint stride = 1u << (step - 1u);
    const uint q = p >> step;
    if ((lid & (2u * stride - 1u)) == 0u && q < oibvh_level_real(shape, level)) {
      OibvhCosts right = none;
      if (2u * q + 1u < oibvh_level_real(shape, level + 1u)) {
        lo = fmin(lo, vload3(2 * (lid + stride), local_boxes));
        hi = fmax(hi, vload3(2 * (lid + stride) + 1, local_boxes));
        right = local_costs[lid + stride];
      }
      const uint i = (1u << level) - 1u + q;
      const OibvhCosts left = mine;
      mine = oibvh_costs(leaf_level, level, candidates, oibvh_box_area(lo, hi, scale),
                         oibvh_end_prim(shape, i) - oibvh_first_prim(shape, i), &left, &right);
      oibvh_store_box(boxes, oibvh_mem(shape, i), lo, hi);
      vstore3(lo, 2 * lid, local_boxes);
      vstore3(hi, 2 * lid + 1, local_boxes);
      local_costs[lid] = mine;
    }
  }

  // The top of this launch hands its figures to the next one (or reports the SAH costs).
  const uint top = bottom - steps;
  const uint q = p >> steps;
  if ((lid & ((1u << steps) - 1u)) == 0u && q < oibvh_level_real(shape, top)) {
    if (top == 0u) {
      const float root_area = oibvh_box_area(lo, hi, scale);
      for (uint c = 0; c < CLBVH_OIBVH_AUTO_CANDIDATES; ++c) {
        const uint cut_leaves = oibvh_level_real(shape, oibvh_cut(leaf_level, c));
        mine.c[c] = root_area > 0.0f ? mine.c[c] / root_area : (float)cut_leaves;
      }
    }
    costs_out[q] = mine;
  }
}
