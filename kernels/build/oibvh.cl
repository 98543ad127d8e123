// The ostensibly-implicit BVH (Chitalu, Dubach, Komura 2020, "Binary Ostensibly-Implicit Trees
// for Fast Collision Detection", CGF 39(2), section 4): boxes only, over
// the Morton-sorted primitives, built bottom-up. The index map (implicit index <-> memory
// index, children, parent, ranges of primitives) is in types.h, shared with the tests.
//
// Storage: 6 floats per real node (lo.xyz, hi.xyz), memory index oibvh_mem(i); no child
// references, no counts, no parent links. The sorted triangles (TriVerts) and the order are
// what the traversal already reads. Leaving out the leaves' boxes at leaf size 1 (the
// traversal computing them from the TriVerts it reads next) builds faster and smaller but
// traces slower: not done (docs/DECISIONS.md).
//
// Construction: launches over one level `bottom` at a time, in the spirit of the reference
// code's (section 4.3), which finishes log2(G) levels per launch in a work-group's local memory
// with a barrier per level. Here each work-item finishes a subtree of OIBVH_SUBTREE_LEVELS
// levels above 2^OIBVH_SUBTREE_LEVELS consecutive nodes of `bottom` by itself, in private
// arrays: no barriers and no local memory. The bottom launch (bottom == L) first gathers its
// leaves' triangles into sorted order (TriVerts, which the traversal reads): all the random
// reads of the build, in passes that keep many cache misses in flight (oibvh_gather_leaves).
// The next launch starts one level above the top of the last, so a tree of L levels takes
// ceil((L + 1) / 7) launches. No atomics and no cross-group communication: every launch reads
// only what the previous launches wrote (the queue is in order). The reference's barrier
// formulation is slower on PoCL, which keeps every private value live across a barrier in a
// per-work-item context array; the gather in split passes, the bottom launch's costs
// specialised per level and the leaves' work folded into the gather's last pass each made the
// stage faster (the figures against the Apetrei stage are in docs/DECISIONS.md).
//
// SAH cost of several leaf sizes in the same pass: the tree with leaf size 2^(s + c) is the
// tree with leaf size 2^s cut at level L - c (same boxes, same memory order, a prefix of the
// memory; clamped to the root). Each node carries one cost per candidate c: at the cut level
// area * primitives, above it area + (left + right), below it nothing; the root's costs divided
// by the root area are the SAH costs (cT = cI = 1, the convention of build/apetrei.cl).

// The cut level of candidate c in a tree of leaf level L.
#include "shared.h"

inline uint oibvh_cut(uint leaf_level, uint c) { return clbvh_sub_sat(leaf_level, c); }

// Node at `level` with box area `area` over `prims` primitives, children's costs left, right.
inline OibvhCosts oibvh_costs(uint leaf_level, uint level, uint candidates, float area, uint prims,
                              const OibvhCosts* left, const OibvhCosts* right) {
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

// Bottom positions per work-item of oibvh_build, as a power of two: 2^6 = 64 (the private
// arrays hold 64 boxes and costs, 3.3 KB, and the bottom launch's gather 4 KB more). With the
// gather in the bottom launch, 64 is faster than 32 and 128 no faster (a long gather run
// keeps more misses in flight; docs/DECISIONS.md).
#define OIBVH_SUBTREE_LEVELS 6u
#define OIBVH_SUBTREE_SIZE (1u << OIBVH_SUBTREE_LEVELS)

// Sorted positions per pass of oibvh_gather_leaves: the whole item at leaf size 1 (shorter runs
// took longer; docs/DECISIONS.md).
#define OIBVH_GATHER_RUN 64u
#if OIBVH_GATHER_RUN < OIBVH_SUBTREE_SIZE
#error "oibvh_gather_single_leaves loads a whole subtree's leaves as one run"
#endif

// oibvh_build_bottom makes the levels one call each, and every candidate's cut lies in its
// subtree.
#if OIBVH_SUBTREE_LEVELS != 6u || CLBVH_OIBVH_AUTO_CANDIDATES > OIBVH_SUBTREE_LEVELS + 1u
#error "oibvh_build_bottom: one oibvh_bottom_level call per level, every cut in the subtree"
#endif

// The vertices of the sorted positions [first, first + run), run <= OIBVH_GATHER_RUN, into a,
// b, c: first every index triple, then every vertex (the passes oibvh_gather_leaves explains).
CLBVH_INLINE void oibvh_load_run(uint first, uint run, __global const float* vertices,
                                 __global const uint* triangles, __global const uint* order,
                                 float3* a, float3* b, float3* c) {
  uint3 t[OIBVH_GATHER_RUN];
  for (uint k = 0; k < run; ++k) t[k] = vload3(order[first + k], triangles);
  for (uint k = 0; k < run; ++k) {
    a[k] = load_vertex(vertices, t[k].x);
    b[k] = load_vertex(vertices, t[k].y);
    c[k] = load_vertex(vertices, t[k].z);
  }
}

// The triangles of the leaves [base, base + count) of `shape` (leaf level L): each sorted
// position's three vertices into tris (TriVerts, the order the traversal reads), each leaf's
// box into lo[0 .. count), hi. In runs of OIBVH_GATHER_RUN positions: first every index
// triple of the run, then every vertex, then the stores and boxes. The reads of a pass do not
// depend on each other and its loop is short, so the out-of-order window holds the cache
// misses of many positions at once (a loop doing all of it per position keeps 3-4 in flight,
// and was slower than the separate gather; docs/DECISIONS.md).
CLBVH_INLINE void oibvh_gather_leaves(OibvhShape shape, uint base, uint count,
                                      __global const float* vertices,
                                      __global const uint* triangles, __global const uint* order,
                                      __global float* tris, float3* lo, float3* hi) {
  for (uint j = 0; j < count; ++j) {
    lo[j] = (float3)(INFINITY);
    hi[j] = (float3)(-INFINITY);
  }
  const uint shift = shape.leaf_shift;
  const uint end = min((base + count) << shift, shape.n);
  for (uint first = base << shift; first < end; first += OIBVH_GATHER_RUN) {
    const uint run = min(OIBVH_GATHER_RUN, end - first);
    float3 a[OIBVH_GATHER_RUN], b[OIBVH_GATHER_RUN], c[OIBVH_GATHER_RUN];
    oibvh_load_run(first, run, vertices, triangles, order, a, b, c);
    for (uint k = 0; k < run; ++k) {
      __global float* tv = tris + 9 * (size_t)(first + k);
      vstore3(a[k], 0, tv);
      vstore3(b[k], 1, tv);
      vstore3(c[k], 2, tv);
      const uint j = ((first + k) >> shift) - base;
      lo[j] = fmin(lo[j], fmin(fmin(a[k], b[k]), c[k]));
      hi[j] = fmax(hi[j], fmax(fmax(a[k], b[k]), c[k]));
    }
  }
}

// oibvh_gather_leaves at leaf size 1 (leaf base + k holds sorted position base + k), the
// leaves' work folded into its last pass: each leaf's box into lo, hi and boxes (at memory
// index mem + k), its SAH term (area * 1) into cost0: faster than the gather followed
// by a loop over the leaves (docs/DECISIONS.md).
CLBVH_INLINE void oibvh_gather_single_leaves(uint base, uint count, float scale,
                                             __global const float* vertices,
                                             __global const uint* triangles,
                                             __global const uint* order, __global float* tris,
                                             float3* lo, float3* hi, float* cost0,
                                             __global float* boxes, uint mem) {
  float3 a[OIBVH_GATHER_RUN], b[OIBVH_GATHER_RUN], c[OIBVH_GATHER_RUN];
  oibvh_load_run(base, count, vertices, triangles, order, a, b, c);
  for (uint k = 0; k < count; ++k) {
    __global float* tv = tris + 9 * (size_t)(base + k);
    vstore3(a[k], 0, tv);
    vstore3(b[k], 1, tv);
    vstore3(c[k], 2, tv);
    // fmin(INFINITY, x) == x: the box oibvh_gather_leaves makes, bit for bit.
    const float3 l = fmin(fmin(a[k], b[k]), c[k]);
    const float3 h = fmax(fmax(a[k], b[k]), c[k]);
    lo[k] = l;
    hi[k] = h;
    cost0[k] = box_area(l, h, scale);
    oibvh_store_box(boxes, mem + k, l, h);
  }
}

// One level of oibvh_build_bottom: level L - step (step a constant once inlined) from the
// `below` nodes of the level under it (in lo, hi, cost), in place; returns its node count. The
// leaves `step` levels down, candidate c's cut L - c is this level for c == step and lies
// below it for c < step: the costs of oibvh_costs bit for bit (the same operations in the same
// order), without its per-candidate selects; the rows c > step are not needed yet.
CLBVH_INLINE uint oibvh_bottom_level(OibvhShape shape, uint w, uint step, uint below, float scale,
                                     float3* lo, float3* hi,
                                     float cost[CLBVH_OIBVH_AUTO_CANDIDATES][OIBVH_SUBTREE_SIZE],
                                     __global float* boxes) {
  const uint level = shape.leaf_level - step;
  const uint level_base = w << (OIBVH_SUBTREE_LEVELS - step);
  const uint count =
      min(oibvh_level_real(shape, level) - level_base, 1u << (OIBVH_SUBTREE_LEVELS - step));
  const uint mem = oibvh_level_first(shape, level) + level_base;
  const uint span = step + shape.leaf_shift;  // log2 of the sorted positions under a node
  for (uint j = 0; j < count; ++j) {
    float3 l = lo[2u * j];
    float3 h = hi[2u * j];
    const bool right = 2u * j + 1u < below;
    if (right) {
      l = fmin(l, lo[2u * j + 1u]);
      h = fmax(h, hi[2u * j + 1u]);
    }
    const float area = box_area(l, h, scale);
    for (uint c = 0; c < CLBVH_OIBVH_AUTO_CANDIDATES; ++c) {
      if (c < step) {
        cost[c][j] = area + (cost[c][2u * j] + (right ? cost[c][2u * j + 1u] : 0.0f));
      } else if (c == step) {
        cost[c][j] = area * (float)min(1u << span, shape.n - ((level_base + j) << span));
      }
    }
    lo[j] = l;
    hi[j] = h;
    oibvh_store_box(boxes, mem + j, l, h);
  }
  return count;
}

// Work-item w of the bottom launch of a tree of L >= OIBVH_SUBTREE_LEVELS levels (bottom == L,
// steps == OIBVH_SUBTREE_LEVELS, so every candidate's cut L - c lies in the item's subtree):
// oibvh_build's results, its triangles gathered here (oibvh_gather_leaves) and its levels
// written out one call each so that each level's candidates are known when it is compiled.
CLBVH_INLINE void oibvh_build_bottom(OibvhShape shape, uint w, uint candidates, float scale,
                                     __global const float* vertices, __global const uint* triangles,
                                     __global const uint* order, __global float* tris,
                                     __global float* boxes, __global OibvhCosts* costs_out) {
  const uint base = w << OIBVH_SUBTREE_LEVELS;
  float3 lo[OIBVH_SUBTREE_SIZE];
  float3 hi[OIBVH_SUBTREE_SIZE];
  float cost[CLBVH_OIBVH_AUTO_CANDIDATES][OIBVH_SUBTREE_SIZE];  // per candidate, per node
  uint count = min(shape.leaves - base, OIBVH_SUBTREE_SIZE);
  const uint mem = oibvh_level_first(shape, shape.leaf_level) + base;
  if (shape.leaf_shift == 0u) {
    oibvh_gather_single_leaves(base, count, scale, vertices, triangles, order, tris, lo, hi,
                               cost[0], boxes, mem);
  } else {
    oibvh_gather_leaves(shape, base, count, vertices, triangles, order, tris, lo, hi);
    for (uint j = 0; j < count; ++j) {
      const uint prims = min(1u << shape.leaf_shift, shape.n - ((base + j) << shape.leaf_shift));
      cost[0][j] = box_area(lo[j], hi[j], scale) * (float)prims;
      oibvh_store_box(boxes, mem + j, lo[j], hi[j]);
    }
  }
  count = oibvh_bottom_level(shape, w, 1u, count, scale, lo, hi, cost, boxes);
  count = oibvh_bottom_level(shape, w, 2u, count, scale, lo, hi, cost, boxes);
  count = oibvh_bottom_level(shape, w, 3u, count, scale, lo, hi, cost, boxes);
  count = oibvh_bottom_level(shape, w, 4u, count, scale, lo, hi, cost, boxes);
  count = oibvh_bottom_level(shape, w, 5u, count, scale, lo, hi, cost, boxes);
  oibvh_bottom_level(shape, w, 6u, count, scale, lo, hi, cost, boxes);
  // The top hands its figures on as oibvh_build's (zero past `candidates`), or is the root.
  const bool root = shape.leaf_level == OIBVH_SUBTREE_LEVELS;
  const float root_area = box_area(lo[0], hi[0], scale);
  OibvhCosts top;
  for (uint c = 0; c < CLBVH_OIBVH_AUTO_CANDIDATES; ++c) {
    const float v = c < candidates ? cost[c][0] : 0.0f;
    const uint cut_leaves = oibvh_level_real(shape, oibvh_cut(shape.leaf_level, c));
    top.c[c] = !root ? v : root_area > 0.0f ? clbvh_div(v, root_area) : (float)cut_leaves;
  }
  costs_out[w] = top;
}

// oibvh_build
// Index space: one work-item w per run of 2^steps consecutive node positions
//   [w * 2^steps, (w + 1) * 2^steps) of level `bottom` of the tree `shape`: the ceil(real
//   nodes of the level / 2^steps) work-items, global size rounded up to any local size;
//   work-items past that count do nothing. Work-item w makes those nodes and the subtree of
//   `steps` levels above them, whose top is node w of level bottom - steps; for bottom == L it
//   first gathers its leaves' triangles (oibvh_gather_leaves), and for steps ==
//   OIBVH_SUBTREE_LEVELS it does all of it in oibvh_build_bottom.
// In:  [0] shape, [1] launch (OibvhLaunch): bottom (<= L), steps (<= min(bottom,
//      OIBVH_SUBTREE_LEVELS)), candidates (1 .. CLBVH_OIBVH_AUTO_CANDIDATES cuts whose SAH cost
//      is computed); [2] vertices (float[3] each), [3] triangles (uint[3] each), [4] order (the
//      triangle at each sorted position; [2]-[4] read for bottom == L), [5] bounds (the scene
//      box: the unit of the areas), [6] costs_in (OibvhCosts per position of level bottom + 1,
//      from the previous launch; unused for bottom == L).
// Out: [7] tris (TriVerts in sorted order; written for bottom == L), [8] boxes (6 floats per
//      real node of levels bottom - steps .. bottom), [9] costs_out (OibvhCosts per position
//      of level bottom - steps, zero past `candidates`; at the root the SAH costs, divided by
//      the root area, or the leaf count of a candidate where the root box has no area).
__kernel void oibvh_build(OibvhShape shape, OibvhLaunch launch, __global const float* vertices,
                          __global const uint* triangles, __global const uint* order,
                          __global const SceneBounds* bounds, __global const OibvhCosts* costs_in,
                          __global float* tris, __global float* boxes,
                          __global OibvhCosts* costs_out) {
  const uint w = get_global_id(0);
  const uint base = w << launch.steps;  // the first position of level `bottom` this item makes
  const uint real_bottom = oibvh_level_real(shape, launch.bottom);
  if (base >= real_bottom) return;
  const uint leaf_level = shape.leaf_level;
  const float scale = area_scale(bounds);
  if (launch.bottom == leaf_level && launch.steps == OIBVH_SUBTREE_LEVELS) {
    oibvh_build_bottom(shape, w, launch.candidates, scale, vertices, triangles, order, tris, boxes,
                       costs_out);
    return;
  }
  const OibvhCosts none = {{0.0f}};
  float3 lo[OIBVH_SUBTREE_SIZE];
  float3 hi[OIBVH_SUBTREE_SIZE];
  OibvhCosts cost[OIBVH_SUBTREE_SIZE];

  // The nodes of level `bottom`: from their triangles (leaves) or their children's boxes.
  uint count = min(real_bottom - base, 1u << launch.steps);  // real ones in this item's run
  if (launch.bottom == leaf_level) {
    oibvh_gather_leaves(shape, base, count, vertices, triangles, order, tris, lo, hi);
    for (uint j = 0; j < count; ++j) {
      const uint i = (1u << launch.bottom) - 1u + base + j;
      cost[j] =
          oibvh_costs(leaf_level, launch.bottom, launch.candidates, box_area(lo[j], hi[j], scale),
                      oibvh_end_prim(shape, i) - oibvh_first_prim(shape, i), &none, &none);
      oibvh_store_box(boxes, oibvh_mem(shape, i), lo[j], hi[j]);
    }
  } else {
    for (uint j = 0; j < count; ++j) {
      const uint p = base + j;
      const uint i = (1u << launch.bottom) - 1u + p;
      float3 l, h;
      const uint m0 = oibvh_mem(shape, oibvh_left(i));
      oibvh_load_box(boxes, m0, &l, &h);
      const OibvhCosts left = costs_in[2u * p];
      OibvhCosts right = none;
      if (2u * p + 1u < oibvh_level_real(shape, launch.bottom + 1u)) {
        float3 rl, rh;
        oibvh_load_box(boxes, m0 + 1u, &rl, &rh);
        l = fmin(l, rl);
        h = fmax(h, rh);
        right = costs_in[2u * p + 1u];
      }
      cost[j] = oibvh_costs(leaf_level, launch.bottom, launch.candidates, box_area(l, h, scale),
                            oibvh_end_prim(shape, i) - oibvh_first_prim(shape, i), &left, &right);
      lo[j] = l;
      hi[j] = h;
      oibvh_store_box(boxes, oibvh_mem(shape, i), l, h);
    }
  }

  // The levels above, in place: node j of the run at level bottom - s has children 2j and
  // 2j + 1 of the level below (the right one real iff 2j + 1 < the count below).
  for (uint step = 1; step <= launch.steps; ++step) {
    const uint level = launch.bottom - step;
    const uint below = count;
    const uint level_base = w << (launch.steps - step);
    count = min(oibvh_level_real(shape, level) - level_base, 1u << (launch.steps - step));
    for (uint j = 0; j < count; ++j) {
      float3 l = lo[2u * j];
      float3 h = hi[2u * j];
      const OibvhCosts left = cost[2u * j];
      OibvhCosts right = none;
      if (2u * j + 1u < below) {
        l = fmin(l, lo[2u * j + 1u]);
        h = fmax(h, hi[2u * j + 1u]);
        right = cost[2u * j + 1u];
      }
      const uint i = (1u << level) - 1u + level_base + j;
      cost[j] = oibvh_costs(leaf_level, level, launch.candidates, box_area(l, h, scale),
                            oibvh_end_prim(shape, i) - oibvh_first_prim(shape, i), &left, &right);
      lo[j] = l;
      hi[j] = h;
      oibvh_store_box(boxes, oibvh_mem(shape, i), l, h);
    }
  }

  // The top of the subtree hands its figures to the next launch (or reports the SAH costs).
  OibvhCosts top = cost[0];
  if (launch.bottom == launch.steps) {
    const float root_area = box_area(lo[0], hi[0], scale);
    for (uint c = 0; c < CLBVH_OIBVH_AUTO_CANDIDATES; ++c) {
      const uint cut_leaves = oibvh_level_real(shape, oibvh_cut(leaf_level, c));
      top.c[c] = root_area > 0.0f ? clbvh_div(top.c[c], root_area) : (float)cut_leaves;
    }
  }
  costs_out[w] = top;
}

// ---- Quantised boxes (BuildOptions::implicit.quantize; the layout in types.h) ---------------
//
// Two launches after the full-precision boxes are built (oibvh_build, into scratch): the frame
// records, then every node's 6 bytes against its frame's record. They read only what the
// launches before them wrote (the queue is in order): no atomics but the status flag.

// The grid of one axis of a frame [lo, hi]: the smallest exponent e, at least
// oibvh_frame_min_exponent, whose origin (lo rounded down to a multiple of 2^e) reaches hi at
// q = 255, as a biased exponent (0 where none up to CLBVH_OIBVH_MAX_EXPONENT does), and the
// origin. Every grid value is then exact (types.h).
inline uint oibvh_frame_axis(float lo, float hi, float* origin) {
  const float extent = hi - lo;  // >= 0; inf where the frame is wider than FLT_MAX
  int e = oibvh_frame_min_exponent(lo, hi);
  // 255 * 2^(ilogb(extent) - 8) < extent: a start below the answer, about two steps away.
  if (extent > 0.0f) e = max(e, ilogb(fmin(extent, FLT_MAX)) - 8);
  for (;; ++e) {
    const float step = as_float((uint)(e + 127) << 23);
    // Exact: a product by the power of two 2^-e (not a division, which OpenCL C lets a device
    // round loosely), |lo| / step < 2^21, and floor of that times step.
    *origin = floor(lo * as_float((uint)(127 - e) << 23)) * step;
    if (*origin + 255.0f * step >= hi) return (uint)(e + 127);
    if (e == CLBVH_OIBVH_MAX_EXPONENT) return 0u;
  }
}

// oibvh_frame_records
// Index space: one work-item per frame record r < frames.count (types.h), global size rounded
//   up to any local size; the others do nothing.
// In:  [0] shape, [1] frames, [2] full (6 floats per real node, memory order, exact unions).
// Out: [3] records (uint4 per frame: the origins' bits, the biased exponents x | y << 8 |
//      z << 16), [4] status (CLBVH_STATUS_OIBVH_UNQUANTIZABLE or'ed in where no exponent fits).
__kernel void oibvh_frame_records(OibvhShape shape, OibvhFrames frames, __global const float* full,
                                  __global uint4* records, __global uint* status) {
  const uint r = get_global_id(0);
  if (r >= frames.count) return;
  uint slot = 0;  // the last used slot whose first record is <= r (slot 0: the root)
  for (uint j = 1; j < CLBVH_OIBVH_FRAME_SLOTS; ++j) {
    if (oibvh_slot_used(shape, j) && frames.first[j] <= r) slot = j;
  }
  const uint level = oibvh_slot_level(shape, slot);
  const uint i = (1u << level) - 1u + (r - frames.first[slot]);
  float3 lo, hi;
  oibvh_load_box(full, oibvh_mem(shape, i), &lo, &hi);
  float ox, oy, oz;
  const uint ex = oibvh_frame_axis(lo.x, hi.x, &ox);
  const uint ey = oibvh_frame_axis(lo.y, hi.y, &oy);
  const uint ez = oibvh_frame_axis(lo.z, hi.z, &oz);
  if (ex == 0u || ey == 0u || ez == 0u) atomic_or(status, CLBVH_STATUS_OIBVH_UNQUANTIZABLE);
  records[r] = (uint4)(as_uint(ox), as_uint(oy), as_uint(oz), ex | ey << 8 | ez << 16);
}

// The grid coordinates of the box [lo, hi] on the grid of `frame`, rounded outward, per axis:
// the largest q with grid(q) <= lo into *ql and the smallest with grid(q) >= hi into *qh (both
// exist: the frame holds the box, grid(0) is at or below its lo, grid(255) at or above its hi).
// The grid values are exact, and the differences round by less than a step and monotonically,
// so the quotient of lo is right or one too high, that of hi right or one too low: one
// correction each decides. Vector selects: no branches. Returns the decoded box in *dl, *dh.
inline void oibvh_quantize_box(uint4 frame, float3 lo, float3 hi, float3* ql, float3* qh,
                               float3* dl, float3* dh) {
  const uint3 biased = (uint3)(frame.w & 0xFFu, (frame.w >> 8) & 0xFFu, (frame.w >> 16) & 0xFFu);
  const float3 origin = as_float3(frame.xyz);
  const float3 step = as_float3(biased << 23);
  const float3 inv = as_float3(((uint3)(254u) - biased) << 23);  // 2^-e: exact
  float3 l = clamp(floor((lo - origin) * inv), 0.0f, 255.0f);
  float3 h = clamp(ceil((hi - origin) * inv), 0.0f, 255.0f);
  const float3 gl = origin + l * step;
  const float3 gh = origin + h * step;
  l = select(l, l - 1.0f, isgreater(gl, lo) & isgreater(l, (float3)(0.0f)));
  h = select(h, h + 1.0f, isless(gh, hi) & isless(h, (float3)(255.0f)));
  *ql = l;
  *qh = h;
  *dl = origin + l * step;
  *dh = origin + h * step;
}

// oibvh_quantize
// Index space: one work-item w per run of `per_item` internal nodes, memory indices
//   [w * per_item, ...) of the internal = node_count - leaves ones (the levels above the
//   leaves come first in memory), global size rounded up to any local size; the others do
//   nothing. Work-item w fills the slots of its nodes: both children's boxes (adjacent in
//   memory, one frame record).
// In:  [0] shape (leaf_level >= 1), [1] frames, [2] per_item, [3] full (as
//      oibvh_frame_records), [4] records (from oibvh_frame_records), [5] bounds (the scene box:
//      the unit of the areas).
// Out: [6] boxes (12 bytes per internal node p at 12 p: its children's lo.xyz, hi.xyz on their
//      frame's grid, a missing right child zero; oibvh_qbox_offset), [7] sah (per work-item the
//      SAH terms of its nodes' children's decoded boxes, cT = cI = 1 as oibvh_build: area for
//      an internal node, area * primitives for a leaf; work-item 0 adds the root's exact area;
//      sah[items] the root's area).
__kernel void oibvh_quantize(OibvhShape shape, OibvhFrames frames, uint per_item,
                             __global const float* full, __global const uint4* records,
                             __global const SceneBounds* bounds, __global uchar* boxes,
                             __global float* sah) {
  const uint w = get_global_id(0);
  const uint internal = shape.node_count - shape.leaves;
  const uint items = (internal + per_item - 1u) / per_item;
  if (w >= items) return;
  const uint begin = w * per_item;
  const uint end = min(begin + per_item, internal);
  const float scale = area_scale(bounds);
  uint i = oibvh_implicit(shape, begin);  // the node of memory index p
  uint level = oibvh_level(i);
  uint next_level_first = oibvh_level_first(shape, level + 1u);
  float sum = 0.0f;
  if (w == 0u) {
    float3 lo, hi;
    oibvh_load_box(full, 0u, &lo, &hi);
    const float root_area = box_area(lo, hi, scale);
    sum = root_area;
    sah[items] = root_area;
  }
  for (uint p = begin; p < end; ++p, ++i) {
    if (p == next_level_first) {  // past the level's last real node: the next level's first
      ++level;
      i = (1u << level) - 1u;
      next_level_first = oibvh_level_first(shape, level + 1u);
    }
    const uint child_level = level + 1u;
    const uint c0 = oibvh_left(i);
    const uint m0 = c0 - oibvh_virtual_above(shape, child_level);
    const bool right_real = c0 + 2u - (1u << child_level) < oibvh_level_real(shape, child_level);
    const uint4 frame = records[oibvh_frame_record(shape, &frames, c0, child_level)];
    const bool leaves = child_level == shape.leaf_level;
    __global uchar* q = boxes + 12u * (size_t)p;
    float3 lo, hi, ql, qh, dl, dh;
    oibvh_load_box(full, m0, &lo, &hi);
    oibvh_quantize_box(frame, lo, hi, &ql, &qh, &dl, &dh);
    vstore3(convert_uchar3(ql), 0, q);
    vstore3(convert_uchar3(qh), 1, q);
    sum += box_area(dl, dh, scale) * (leaves ? (float)oibvh_leaf_count(shape, c0) : 1.0f);
    if (right_real) {
      oibvh_load_box(full, m0 + 1u, &lo, &hi);
      oibvh_quantize_box(frame, lo, hi, &ql, &qh, &dl, &dh);
      vstore3(convert_uchar3(ql), 2, q);
      vstore3(convert_uchar3(qh), 3, q);
      sum += box_area(dl, dh, scale) * (leaves ? (float)oibvh_leaf_count(shape, c0 + 1u) : 1.0f);
    } else {
      vstore3((uchar3)(0), 2, q);
      vstore3((uchar3)(0), 3, q);
    }
  }
  sah[w] = sum;
}
