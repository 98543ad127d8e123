// The layout of BuildOptions::hlbvh.cluster_sah. The top tree is built over the clusters' boxes
// first; then the clusters are laid out in the top tree's order, so that every top-level node
// covers a contiguous range of positions, and the maximal top-level subtrees of at most
// SAH_UNIT primitives (and the clusters larger than that) become the units that
// hlbvh_cluster_sah rebuilds from their primitives: below SAH_UNIT primitives nothing is
// bound to the Morton grid any more, and the SAH collapse can merge primitives of several
// clusters into one leaf. hlbvh_finish then joins the units' records as it joins clusters.

#include "handshake.h"
#include "hlbvh.h"
#include "shared.h"

// (Not SAH_SMALL: lib/hlbvh.cpp holds the same bound as kSahUnit.)
#define SAH_UNIT 32

// hlbvh_cluster_boxes
// Index space: C work-items (any local size), one per Morton cluster.
// In:  [0] first (Morton cluster starts), [1] C, [2] order, [3] vertices, [4] triangles
// Out: [5] clusters: the box of each cluster's triangles (the other fields are not used by
//      the top-level build and are written later by hlbvh_cluster_sah).
__kernel void hlbvh_cluster_boxes(__global const uint* first, uint count,
                                  __global const uint* order, __global const float* vertices,
                                  __global const uint* triangles, __global HlbvhCluster* clusters) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  float3 lo = (float3)(FLT_MAX);
  float3 hi = (float3)(-FLT_MAX);
  for (uint p = first[j]; p < first[j + 1]; ++p) {
    const uint3 t = vload3(order[p], triangles);
    const float3 a = load_vertex(vertices, t.x);
    const float3 b = load_vertex(vertices, t.y);
    const float3 c = load_vertex(vertices, t.z);
    lo = min(lo, min(min(a, b), c));
    hi = max(hi, max(max(a, b), c));
  }
  vstore3(lo, 0, clusters[j].lo);
  vstore3(hi, 0, clusters[j].hi);
}

// hlbvh_layout
// Index space: one work-item (a serial pass over the C clusters; about C * 10 operations).
// The position of Morton cluster j in the top tree's order is s + side for its link (s,
// side): the left child of split s is the last cluster of the left range, position s, the
// right child the first of the right range, s + 1.
// In:  [0] first (Morton cluster starts, C + 1), [1] C, [2] cluster_link (by Morton index)
// Out: [3] at: the Morton index at each position; [4] new_first: C + 1 starts in the new
//      order; [5] new_link: the links by position.
__kernel void hlbvh_layout(__global const uint* first, uint count,
                           __global const uint2* cluster_link, __global uint* at,
                           __global uint* new_first, __global uint2* new_link) {
  if (get_global_id(0) != 0) return;
  for (uint j = 0; j < count; ++j) {
    const uint2 link = cluster_link[j];
    at[link.x + link.y] = j;
  }
  uint sum = 0;
  for (uint q = 0; q < count; ++q) {
    const uint j = at[q];
    new_first[q] = sum;
    sum += first[j + 1] - first[j];
    new_link[q] = cluster_link[j];
  }
  new_first[count] = sum;
}

// hlbvh_permute
// Index space: C work-items (any local size), one per position of the new cluster order.
// In:  [0] first (Morton starts), [1] new_first, [2] at, [3] C, [4] order (Morton order)
// Out: [5] new_order: each cluster's triangles moved to its new range, in the same order.
__kernel void hlbvh_permute(__global const uint* first, __global const uint* new_first,
                            __global const uint* at, uint count, __global const uint* order,
                            __global uint* new_order) {
  const uint q = get_global_id(0);
  if (q >= count) return;
  const uint j = at[q];
  const uint from = first[j];
  const uint to = new_first[q];
  for (uint i = 0; i < first[j + 1] - from; ++i) new_order[to + i] = order[from + i];
}

// hlbvh_units
// Index space: C work-items (any local size), one per cluster position q; C >= 2.
// Bottom-up over the top tree as in hlbvh_finish (the same flags protocol; the only datum, the
// range end, travels in the flag itself, so no mailbox): each
// work-item carries its subtree's range of positions [a, b] of the new order; at each split
// the first arrival stores its range end for the sibling and stops, the second has the
// node's range. A node of more than SAH_UNIT primitives ends the walk, and each child of it
// with at most SAH_UNIT primitives is a unit (unit_end[a] = b + 1 and unit_link[a] = its
// link; unit_end stays 0 elsewhere); so is a cluster of more than SAH_UNIT primitives by itself.
// The root has more than SAH_UNIT primitives (n > SAH_UNIT is the host's precondition).
// In:  [0] C, [1] first (starts in the new order, C + 1), [2] cluster_link (by position),
//      [3] top_link
// In/out: [4] flags (CLBVH_INVALID at the top-level slots on entry and again on exit)
// Out: [5] unit_end (all 0 on entry), [6] unit_link (by the first cluster position of each
//      unit)
__kernel void hlbvh_units(uint count, __global const uint* first,
                          __global const uint2* cluster_link, __global const uint2* top_link,
                          __global uint* flags, __global uint* unit_end,
                          __global uint2* unit_link) {
  const uint q = get_global_id(0);
  if (q >= count) return;
  uint a = q;
  uint b = q;
  uint2 link = cluster_link[q];
  if (first[q + 1] - first[q] > SAH_UNIT) {
    unit_end[q] = q + 1;
    unit_link[q] = link;
  }
  while (true) {
    const uint s = link.x;
    const uint side = link.y;
    const uint slot = first[s + 1] - 1;
    // The first arrival leaves the end of its range that its sibling lacks: a left child its
    // first position, a right child its last.
    const uint other = atomic_xchg(&flags[slot], side == 0 ? a : b);
    if (other == CLBVH_INVALID) return;
    flag_reset(&flags[slot]);
    // Our range and the sibling's.
    const uint mine_a = a;
    const uint mine_b = b;
    const uint sib_a = side == 0 ? s + 1 : other;
    const uint sib_b = side == 0 ? other : s;
    a = min(mine_a, sib_a);
    b = max(mine_b, sib_b);
    if (first[b + 1] - first[a] > SAH_UNIT) {
      // Each small child is a unit (a large one was handled below it).
      if (first[mine_b + 1] - first[mine_a] <= SAH_UNIT) {
        unit_end[mine_a] = mine_b + 1;
        unit_link[mine_a] = (uint2)(s, side);
      }
      if (first[sib_b + 1] - first[sib_a] <= SAH_UNIT) {
        unit_end[sib_a] = sib_b + 1;
        unit_link[sib_a] = (uint2)(s, 1 - side);
      }
    }
    link = top_link[s];
    if (link.x == CLBVH_INVALID) return;
  }
}

// hlbvh_unit_list
// Index space: one work-item (a serial pass over the C cluster positions).
// In:  [0] C, [1] first (starts in the new order), [2] unit_end, [3] unit_link (by position)
// Out: [4] header: HEADER_COUNT = the unit count U; [5] units_first: U + 1 starts, ascending;
//      [6] units_link: the link of each unit (parent split, side).
__kernel void hlbvh_unit_list(uint count, __global const uint* first, __global const uint* unit_end,
                              __global const uint2* unit_link, __global uint* header,
                              __global uint* units_first, __global uint2* units_link) {
  if (get_global_id(0) != 0) return;
  uint u = 0;
  uint q = 0;
  while (q < count) {
    const uint end = unit_end[q];
    units_first[u] = first[q];
    units_link[u] = unit_link[q];
    ++u;
    // A missing end (never expected) would loop forever; one cluster steps on instead.
    q = end > q ? end : q + 1;
  }
  units_first[u] = first[count];
  header[HEADER_COUNT] = u;
}
