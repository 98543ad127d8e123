// Stackless traversal of an ostensibly-implicit tree (build/oibvh.cl; the index map in
// types.h), after Binder & Keller 2016 (trace/stackless.cl): closest hit and any hit.
//
// On an implicit tree the key IS the node: the heap number of implicit index i is i + 1 (root
// 1, children key << 1 | side), so backtracking needs no hash: the postponed node is implicit
// index key - 1, and its box lies at oibvh_mem(key - 1). The visit is trace/stack.cl's
// traverse_implicit_visit, operation for operation (the same hits, bit for bit); a missing
// right child (the right edge of the tree) is never hit, so it is never entered or postponed.
// State: node, key, trail and `pending`, the node postponed last while its box test is known
// to pass (as for the other trees; it spares the re-test, which costs a decode on quantised
//
// Build-time defines (set by the host, part of the program cache key):
//   CLBVH_OIBVH_QUANTIZED  1: the boxes are quantised, 6 bytes per node on the grid of their
//                frame record (types.h); default 0, full-precision boxes.
//   CLBVH_STATS  1: the statistics variant, with one more argument (per-ray counters).

#include "implicit.h"
#include "stackless.h"

// boxes).

// Backtracking: climbs to the deepest postponed sibling and enters it, or goes on with the
// next one when it is missed now. Returns false when nothing is left. As in bk_backtrack, the
// box is re-tested against the current closest hit only where that can cull: not for the node
// in `pending` (postponed last, and no hit has shortened the ray since), not for any-hit (its
// bound is still the ray's tmax, against which the node was accepted), and not on quantised
// boxes, where the decode costs more than the visits the cull saves (docs/DECISIONS.md); the
// next visit tests the node's children anyway, as the stack kernel does after a pop.
inline bool bk_implicit_backtrack(const TraceRay* ray, BkTraversal* s, const OibvhTree* tree,
                                  bool any) {
  while (s->trail != 0) {
    const uint up = (uint)clbvh_ctz64(s->trail);
    s->trail = (s->trail >> up) ^ 1ul;
    s->key = (s->key >> up) ^ 1ul;
    const uint node = (uint)s->key - 1u;
    if (any || s->pending == node || CLBVH_OIBVH_QUANTIZED) {
      s->node = node;
      s->pending = CLBVH_INVALID;
      return true;
    }
    const uint level = oibvh_level(node);
    float3 lo, hi;
    oibvh_node_box(tree, node, level, node - oibvh_virtual_above(tree->shape, level), &lo, &hi);
    float entry;
    if (intersect_box(ray, lo, hi, ray->box_tmin, s->hit.box_tmax, &entry)) {
      s->node = node;
      return true;
    }
  }
  return false;
}

// One visit of internal node s->node (implicit index s->key - 1). Returns false when the ray
// is done: nothing postponed is left, or an any-hit was found.
CLBVH_INLINE bool bk_implicit_visit(const TraceRay* ray, BkTraversal* s, const OibvhTree* tree,
                                    __global const float* tris, __global const uint* order,
                                    bool any) {
  bool hit0, hit1, leaves;
  float entry0, entry1;
  const uint c0 = oibvh_test_children(ray, tree, s->node, s->hit.box_tmax, &hit0, &hit1, &entry0,
                                      &entry1, &leaves);
  const OibvhShape shape = tree->shape;
  STATS_COUNT(s->visits);
  if (leaves) {
    const float box_tmax = s->hit.box_tmax;
    if (hit0 && bk_intersect_leaf(ray, s, tris, order, oibvh_leaf_first(shape, c0),
                                  oibvh_leaf_count(shape, c0), any)) {
      return false;
    }
    if (hit1 && bk_intersect_leaf(ray, s, tris, order, oibvh_leaf_first(shape, c0 + 1u),
                                  oibvh_leaf_count(shape, c0 + 1u), any)) {
      return false;
    }
    // A nearer closest hit: the cached postponed node may be missed now.
    if (s->hit.box_tmax != box_tmax) s->pending = CLBVH_INVALID;
  } else {
    const bool go0 = hit0 && entry0 <= s->hit.box_tmax;
    const bool go1 = hit1 && entry1 <= s->hit.box_tmax;
    if (go0 || go1) {
      // Both: the nearer first (child 0 on a tie), the other postponed and cached.
      const bool first1 = go0 && go1 ? entry1 < entry0 : go1;
      s->key = (s->key << 1) | (first1 ? 1ul : 0ul);
      s->trail = (s->trail << 1) | (go0 && go1 ? 1ul : 0ul);
      if (go0 && go1) s->pending = first1 ? c0 : c0 + 1u;
      s->node = first1 ? c0 + 1u : c0;
      return true;
    }
  }
  return bk_implicit_backtrack(ray, s, tree, any);
}

inline void bk_implicit_traverse_ray(float8 r, const OibvhTree* tree, __global const float* tris,
                                     __global const uint* order, bool any, BkTraversal* s) {
  TraceRay ray;
  // The root is implicit index 0 (key 1); a tree of one leaf holds all n primitives in it.
  const uint root_count = tree->shape.leaf_level == 0u ? tree->shape.n : 0u;
  if (!bk_start(r, &ray, s, tris, order, 0u, root_count, any)) return;
  while (bk_implicit_visit(&ray, s, tree, tris, order, any)) {
  }
}

// traverse_bk_implicit_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] rays, [1] ray_count (as traverse_bk_closest), [2] boxes (the implicit tree's,
//      memory order: 6 floats per real node, or 6 bytes with CLBVH_OIBVH_QUANTIZED), [3] tris,
//      [4] order (as traverse_bk_closest), [5] shape (OibvhShape, n >= 1), [6] frames (the
//      frame records; quantised only, else unused), [7] at (OibvhFrames of the shape).
// Out: [8] hits, [9] counters (CLBVH_STATS only), as traverse_bk_closest.
__kernel void traverse_bk_implicit_closest(__global const float8* rays, uint ray_count,
                                           __global const float* boxes, __global const float* tris,
                                           __global const uint* order, OibvhShape shape,
                                           __global const uint4* frames, OibvhFrames at,
                                           __global float4* hits STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  BkTraversal s;
  bk_implicit_traverse_ray(rays[i], &tree, tris, order, false, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_bk_implicit_any
// Index space and inputs [0]-[7] as traverse_bk_implicit_closest; the search stops at the
// first hit within [tmin, tmax].
// Out: [8] occluded (uchar: 1 hit, 0 none), [9] counters as above.
__kernel void traverse_bk_implicit_any(__global const float8* rays, uint ray_count,
                                       __global const float* boxes, __global const float* tris,
                                       __global const uint* order, OibvhShape shape,
                                       __global const uint4* frames, OibvhFrames at,
                                       __global uchar* occluded STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  BkTraversal s;
  bk_implicit_traverse_ray(rays[i], &tree, tris, order, true, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}
