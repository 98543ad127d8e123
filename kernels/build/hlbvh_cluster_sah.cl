// SAH subtrees (BuildOptions::hlbvh.cluster_sah): in place of the Apetrei radix tree, each unit's
// subtree (a cluster's, or a small top-level subtree's: hlbvh_units) is built from its
// primitives (at most SAH_SMALL) by full SAH sweeps (sweep_split), down to one primitive per leaf
// or a leaf by the termination rule, then collapsed bottom-up by the same SAH rule as apetrei_build
// (a subtree of at most max_leaf primitives becomes one leaf where that is no dearer; cT = cI = 1),
// which is optimal for the topology. The primitives of each node are a contiguous range of sorted
// positions, so the numbering of build/apetrei.cl holds: the node over [b, e) split after position
// b + nl - 1
// is stored in slot b + nl - 1, and the cluster's last position stays free for the top level.

#include "hlbvh.h"
#include "hlbvh_sweep.h"
#include "shared.h"

// Figures of one cluster-internal slot while the SAH subtree is built (scratch).
typedef struct SahSlot {
  uint begin;      // first sorted position of the node's range
  uint count;      // primitives in the range
  float cost;      // SAH cost of the node's subtree (after the collapse), not divided by the root
  uint height;     // internal levels (0 when collapsed)
  uint inner;      // reachable internal nodes (0 when collapsed)
  uint leaves;     // reachable leaves (1 when collapsed)
  uint collapsed;  // nonzero: the subtree is one leaf over [begin, begin + count)
  uint unused;
} SahSlot;

inline float3 sah_box_lo(__global const float* boxes, uint p) { return vload3(2 * p, boxes); }
inline float3 sah_box_hi(__global const float* boxes, uint p) { return vload3(2 * p + 1, boxes); }
inline void store_box_child(__global BvhChild* slot, float3 lo, float3 hi, uint ref, uint count) {
  vstore3(lo, 0, slot->lo);
  vstore3(hi, 0, slot->hi);
  slot->ref = ref;
  slot->count = count;
}

// The sweep over the range [b, e) of at most SAH_SMALL primitives, on private copies (the
// numbering of this section): `list` holds the range's primitives (their Morton positions) and
// gets them back in the subtree's leaf order; the range's root links itself into
// nodes[parent].child[up_side] (nothing when parent is CLBVH_INVALID, as for a whole unit);
// every split is appended to node_list[*listed] (parents first). The sweeps of the section
// "Full SAH sweeps" above: a node is one mask per axis, so a sweep walks the set bits in order
// and a partition is a few masks in registers, not a stable partition through memory per axis.
inline void sah_small(uint b, uint e, uint parent, uint up_side, __global uint* list,
                      __global const float* boxes, __global BvhNode* nodes,
                      __global uint* node_list, uint* listed, __global SahSlot* slots,
                      uint max_leaf, uint leaf_lanes, float area_unit) {
  const uint k = e - b;
  float3 blo[SAH_SMALL];
  float3 bhi[SAH_SMALL];
  // The boxes in units of the scene's largest extent, for the sweeps' areas (no extent
  // overflows there; scaling by a positive factor keeps every min and max).
  float3 slo[SAH_SMALL];
  float3 shi[SAH_SMALL];
  float4 center[SAH_SMALL];  // x, y, z: the centroid; w unused
  uint prim[SAH_SMALL];
  uchar sorted[3][SAH_SMALL];   // the primitive (0..k-1) of each rank, per axis
  uchar rank_of[3][SAH_SMALL];  // the rank of each primitive, per axis
  uchar out[SAH_SMALL];         // the primitive at each position of the leaf order
  for (uint i = 0; i < k; ++i) {
    const uint p = list[b + i];
    prim[i] = p;
    blo[i] = sah_box_lo(boxes, p);
    bhi[i] = sah_box_hi(boxes, p);
    center[i] = (float4)(blo[i] * 0.5f + bhi[i] * 0.5f, 0.0f);
    slo[i] = blo[i] * area_unit;
    shi[i] = bhi[i] * area_unit;
  }
  // Sorted by centroid on all three axes, ties by Morton position: the list of a range handed
  // here is ascending in position (hlbvh_cluster_sah's stable partitions keep it so).
  sweep_rank(center, k, sorted, rank_of);
  SweepNode stack[SWEEP_PENDING];
  stack[0].mask[0] = stack[0].mask[1] = stack[0].mask[2] = k == 64 ? ~0ul : (1ul << k) - 1ul;
  stack[0].parent = parent;
  stack[0].begin = 0;
  stack[0].side = (uchar)up_side;
  uint top = 1;
  if (k == 1) out[0] = 0;
  float4 right_area[SAH_SMALL];  // the three axes' areas right of each plane
  while (top > 0) {
    const SweepNode node = stack[--top];
    const ulong mask0 = node.mask[0];
    const ulong mask1 = node.mask[1];
    const ulong mask2 = node.mask[2];
    const uint m = (uint)popcount(mask0);
    if (m == 1) continue;  // only a one-primitive root gets here; it needs no node
    uint best_left = 0;
    float best_cost = 0.0f;
    float node_area = 0.0f;
    uint best_axis = sweep_split(mask0, mask1, mask2, m, sorted, slo, shi, center, false,
                                 right_area, &best_left, &best_cost, &node_area);
    if (best_axis == 3) best_axis = 0;  // (every plane is a candidate: not reached)
    // A range of at most max_leaf primitives below the root stays one leaf where that costs no
    // more than its best split with both sides as leaves (the termination rule of Wald 2007,
    // section 3, with cT = cI = 1): building the subtree below it only for the collapse to
    // undo it is most of the work at the bottom levels. The collapse of hlbvh_cluster_sah
    // still decides every node that is built, so this only leaves out subtrees that are
    // dearer than the leaf by the estimate; a side of two or three primitives costed as a
    // leaf is an upper bound of its subtree's cost.
    if (node.parent != CLBVH_INVALID && m <= max_leaf &&
        leaf_sah_cost(node_area, m, leaf_lanes) <= node_area + best_cost) {
      nodes[node.parent].child[node.side].ref = b + node.begin;
      nodes[node.parent].child[node.side].count = m;
      ulong rest = mask0;
      for (uint i = 0; i < m; ++i) {
        out[node.begin + i] = sorted[0][lowest_bit(rest)];
        rest &= rest - 1ul;
      }
      continue;
    }
    const uint s = b + node.begin + best_left - 1;
    node_list[(*listed)++] = s;
    slots[s].begin = b + node.begin;
    slots[s].count = m;
    if (node.parent != CLBVH_INVALID) nodes[node.parent].child[node.side].ref = s;
    // The left side: the best axis's first best_left ranks, mapped to the ranks of the other
    // axes; the right side is the rest of each mask.
    ulong left_mask[3];
    float3 side_lo[2];
    float3 side_hi[2];
    sweep_partition(best_axis == 0 ? mask0 : (best_axis == 1 ? mask1 : mask2), m, best_axis,
                    best_left, sorted, rank_of, blo, bhi, left_mask, side_lo, side_hi);
    ulong side_mask[2][3];
    sweep_sides(&node, left_mask, side_mask);
    const uint child_begin[2] = {node.begin, node.begin + best_left};
    const uint child_size[2] = {best_left, m - best_left};
    for (uint c = 0; c < 2; ++c) {
      const bool one = child_size[c] == 1;
      store_box_child(&nodes[s].child[c], side_lo[c], side_hi[c],
                      one ? b + child_begin[c] : CLBVH_INVALID, one ? 1u : 0u);
      if (one) out[child_begin[c]] = sorted[0][lowest_bit(side_mask[c][0])];
    }
    sweep_push(stack, &top, &node, side_mask, best_left, m, s);
  }
  for (uint i = 0; i < k; ++i) list[b + i] = prim[out[i]];
}

// hlbvh_cluster_sah
// Index space: U work-items (any local size), one per unit (a cluster, or with the layout of
// hlbvh_units a maximal top-level subtree of at most SAH_UNIT primitives); U >= 2. A
// work-item builds its unit's subtree serially by the full sweep of sah_small; work-items
// share nothing (each owns the positions [first[u], first[u + 1]) of every array below).
// Every unit has at most SAH_SMALL primitives: the host cuts larger clusters into runs of at
// most that many (hlbvh_chunk_clusters; kSahChunk in lib/hlbvh.cpp).
// In:  [0] first (U + 1 unit starts), [1] U, [2] order_in (the triangle at each position),
//      [3] vertices, [4] triangles, [5] max_leaf, [6] leaf_lanes (as ApetreiParams'), [7] bounds
//      (area unit).
// Out: [8] order_out (the triangle at each position of the new order), [9] tris (vertices in
//      that order), [10] nodes (the unit-internal slots), [11] clusters (one record per unit,
//      as apetrei_build writes a cluster's), [12] node_list: from first[u], the unit's
//      reachable internal nodes, parents before children (what the refit walks backwards).
// Scratch (by position): [13] boxes (6 floats each), [14] list, [15] slots (SahSlot per node
//      slot).
__kernel void hlbvh_cluster_sah(__global const uint* first, uint count,
                                __global const uint* order_in, __global const float* vertices,
                                __global const uint* triangles, uint max_leaf, uint leaf_lanes,
                                __global const SceneBounds* bounds, __global uint* order_out,
                                __global TriVerts* tris, __global BvhNode* nodes,
                                __global HlbvhCluster* clusters, __global uint* node_list,
                                __global float* boxes, __global uint* list,
                                __global SahSlot* slots) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  const float area_unit = area_scale(bounds);
  const uint b0 = first[j];
  const uint e0 = first[j + 1];
  const uint k = e0 - b0;

  // The primitives' boxes by their position in order_in; the list of the unit's primitives.
  for (uint p = b0; p < e0; ++p) {
    const uint3 t = vload3(order_in[p], triangles);
    const float3 a = load_vertex(vertices, t.x);
    const float3 b = load_vertex(vertices, t.y);
    const float3 c = load_vertex(vertices, t.z);
    vstore3(min(min(a, b), c), 2 * p, boxes);
    vstore3(max(max(a, b), c), 2 * p + 1, boxes);
    list[p] = p;
  }
  uint listed = 0;
  sah_small(b0, e0, CLBVH_INVALID, 0, list, boxes, nodes, node_list + b0, &listed, slots, max_leaf,
            leaf_lanes, area_unit);

  // The new order: the list holds every leaf's primitives at the leaf's positions.
  for (uint p = b0; p < e0; ++p) {
    const uint old = list[p];
    const uint tri = order_in[old];
    order_out[p] = tri;
    const uint3 t = vload3(tri, triangles);
    vstore3(load_vertex(vertices, t.x), 0, tris[p].v);
    vstore3(load_vertex(vertices, t.y), 1, tris[p].v);
    vstore3(load_vertex(vertices, t.z), 2, tris[p].v);
  }

  // The SAH collapse, children before parents (the list backwards).
  for (uint i = listed; i-- > 0;) {
    const uint s = node_list[b0 + i];
    float3 lo = (float3)(FLT_MAX);
    float3 hi = (float3)(-FLT_MAX);
    float cost = 0.0f;
    uint height = 0;
    uint inner = 0;
    uint leaves = 0;
    for (uint c = 0; c < 2; ++c) {
      __global BvhChild* child = &nodes[s].child[c];
      const float3 clo = vload3(0, child->lo);
      const float3 chi = vload3(0, child->hi);
      lo = min(lo, clo);
      hi = max(hi, chi);
      if (child->count > 0) {
        cost += leaf_sah_cost(box_area(clo, chi, area_unit), child->count, leaf_lanes);
        leaves += 1;
        continue;
      }
      __global const SahSlot* below = &slots[child->ref];
      if (below->collapsed) {
        child->ref = below->begin;
        child->count = below->count;
        leaves += 1;
      } else {
        height = max(height, below->height);
        inner += below->inner;
        leaves += below->leaves;
      }
      cost += below->cost;
    }
    const float area = box_area(lo, hi, area_unit);
    const uint m = slots[s].count;
    const float inner_cost = area + cost;
    const float leaf_cost = leaf_sah_cost(area, m, leaf_lanes);
    const bool collapse = m <= max_leaf && leaf_cost <= inner_cost;
    slots[s].collapsed = collapse;
    slots[s].cost = collapse ? leaf_cost : inner_cost;
    slots[s].height = collapse ? 0 : 1 + height;
    slots[s].inner = collapse ? 0 : 1 + inner;
    slots[s].leaves = collapse ? 1 : leaves;
  }

  // The cluster's record, and its list cut down to the reachable nodes (parents first: a node
  // is reachable when its parent is and it was not collapsed).
  HlbvhCluster record;
  if (k == 1) {
    const float3 lo = sah_box_lo(boxes, b0);
    const float3 hi = sah_box_hi(boxes, b0);
    vstore3(lo, 0, record.lo);
    vstore3(hi, 0, record.hi);
    record.ref = b0;
    record.count = 1;
    record.cost = box_area(lo, hi, area_unit);
    record.height = 0;
    record.inner = 0;
    record.leaves = 1;
  } else {
    const uint root = node_list[b0];
    const float3 lo = min(vload3(0, nodes[root].child[0].lo), vload3(0, nodes[root].child[1].lo));
    const float3 hi = max(vload3(0, nodes[root].child[0].hi), vload3(0, nodes[root].child[1].hi));
    vstore3(lo, 0, record.lo);
    vstore3(hi, 0, record.hi);
    const bool collapsed = slots[root].collapsed;
    record.ref = collapsed ? b0 : root;
    record.count = collapsed ? k : 0;
    record.cost = slots[root].cost;
    record.height = slots[root].height;
    record.inner = slots[root].inner;
    record.leaves = slots[root].leaves;
    // Mark reachability in `collapsed` (1: unreachable or collapsed), then compact the list.
    uint kept = 0;
    for (uint i = 0; i < listed; ++i) {
      const uint s = node_list[b0 + i];
      if (slots[s].collapsed) continue;
      node_list[b0 + kept++] = s;
      for (uint c = 0; c < 2; ++c) {
        const BvhChild child = nodes[s].child[c];
        if (child.count == 0) continue;
        // A leaf child: an internal slot below it (a collapsed subtree) is unreachable.
        if (child.count > 1) {
          for (uint q = child.ref; q < child.ref + child.count - 1; ++q) slots[q].collapsed = 1;
        }
      }
    }
  }
  clusters[j] = record;
}

// hlbvh_cluster_sah_refit
// Index space: C work-items (any local size), one per cluster built by hlbvh_cluster_sah.
// The boxes of the cluster's subtree for new vertices, its topology kept: the triangles'
// vertices in the tree's order, then the reachable internal nodes children first (node_list
// backwards), then the cluster's record (box and SAH cost; the other figures stay).
// In:  [0] first, [1] C, [2] order (the tree's), [3] vertices, [4] triangles, [5] node_list,
//      [6] bounds
// In/out: [7] tris, [8] nodes, [9] clusters.
__kernel void hlbvh_cluster_sah_refit(__global const uint* first, uint count,
                                      __global const uint* order, __global const float* vertices,
                                      __global const uint* triangles,
                                      __global const uint* node_list,
                                      __global const SceneBounds* bounds, __global TriVerts* tris,
                                      __global BvhNode* nodes, __global HlbvhCluster* clusters) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  const float area_unit = area_scale(bounds);
  const uint b0 = first[j];
  const uint e0 = first[j + 1];
  for (uint p = b0; p < e0; ++p) {
    const uint3 t = vload3(order[p], triangles);
    vstore3(load_vertex(vertices, t.x), 0, tris[p].v);
    vstore3(load_vertex(vertices, t.y), 1, tris[p].v);
    vstore3(load_vertex(vertices, t.z), 2, tris[p].v);
  }
  __global HlbvhCluster* record = &clusters[j];
  float3 lo = (float3)(FLT_MAX);
  float3 hi = (float3)(-FLT_MAX);
  float cost = 0.0f;
  if (record->count > 0) {
    for (uint p = record->ref; p < record->ref + record->count; ++p) {
      for (uint v = 0; v < 3; ++v) {
        const float3 x = vload3(v, tris[p].v);
        lo = min(lo, x);
        hi = max(hi, x);
      }
    }
    cost = box_area(lo, hi, area_unit) * (float)record->count;
  } else {
    for (uint i = record->inner; i-- > 0;) {
      const uint s = node_list[b0 + i];
      for (uint c = 0; c < 2; ++c) {
        __global BvhChild* child = &nodes[s].child[c];
        float3 clo = (float3)(FLT_MAX);
        float3 chi = (float3)(-FLT_MAX);
        if (child->count > 0) {
          for (uint p = child->ref; p < child->ref + child->count; ++p) {
            for (uint v = 0; v < 3; ++v) {
              const float3 x = vload3(v, tris[p].v);
              clo = min(clo, x);
              chi = max(chi, x);
            }
          }
          cost += box_area(clo, chi, area_unit) * (float)child->count;
        } else {
          __global const BvhNode* below = &nodes[child->ref];
          clo = min(vload3(0, below->child[0].lo), vload3(0, below->child[1].lo));
          chi = max(vload3(0, below->child[0].hi), vload3(0, below->child[1].hi));
          cost += box_area(clo, chi, area_unit);
        }
        vstore3(clo, 0, child->lo);
        vstore3(chi, 0, child->hi);
      }
    }
    const uint root = record->ref;
    lo = min(vload3(0, nodes[root].child[0].lo), vload3(0, nodes[root].child[1].lo));
    hi = max(vload3(0, nodes[root].child[0].hi), vload3(0, nodes[root].child[1].hi));
    cost += box_area(lo, hi, area_unit);
  }
  vstore3(lo, 0, record->lo);
  vstore3(hi, 0, record->hi);
  record->cost = cost;
}
