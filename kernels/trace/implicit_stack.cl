// Stack-based traversal of an ostensibly-implicit tree (build/oibvh.cl; the index map in
// types.h): closest hit and any hit, with the visit order, stack and tie rule of
// trace/stack.cl's binary visit.
//
// The same visit over an implicit tree: the stack holds implicit indices, a node's children
// are 2i + 1 and 2i + 2 (their boxes adjacent in memory at oibvh_mem(2i + 1)), and both are
// leaves on the tree's last level. A missing right child (the right edge of the tree) is a
// child that is never hit (oibvh_test_children), as a CLBVH_INVALID reference is above.
//
// Build-time defines (set by the host, part of the program cache key):
//   STACK_SIZE   entries of the private stack (trace/stack.h), chosen from the tree's depth.
//   CLBVH_OIBVH_QUANTIZED  1: the boxes are quantised, 6 bytes per node on the grid of their
//                frame record (types.h); default 0, full-precision boxes.
//   CLBVH_STATS  1: the statistics variant, with one more argument (per-ray counters).
//
// A push that would overflow the stack sets CLBVH_STATUS_STACK_OVERFLOW in the status word and
// stops that ray (the host raises clbvh::Error).

#include "implicit.h"
#include "stack.h"

// One visit of internal node s->node (implicit index). Returns false when the ray is done.
CLBVH_INLINE bool traverse_implicit_visit(const TraceRay* ray, Traversal* s, const OibvhTree* tree,
                                          __global const float* tris, __global const uint* order,
                                          bool any, __global uint* status) {
  bool hit0, hit1, leaves;
  float entry0, entry1;
  const uint c0 = oibvh_test_children(ray, tree, s->node, s->hit.box_tmax, &hit0, &hit1, &entry0,
                                      &entry1, &leaves);
  const OibvhShape shape = tree->shape;
  STATS_COUNT(s->visits);
  if (leaves) {
    if (hit0 && intersect_leaf(ray, &s->hit, tris, order, oibvh_leaf_first(shape, c0),
                               oibvh_leaf_count(shape, c0), any)) {
      return false;
    }
    if (hit1 && intersect_leaf(ray, &s->hit, tris, order, oibvh_leaf_first(shape, c0 + 1u),
                               oibvh_leaf_count(shape, c0 + 1u), any)) {
      return false;
    }
  } else {
    const bool go0 = hit0 && entry0 <= s->hit.box_tmax;
    const bool go1 = hit1 && entry1 <= s->hit.box_tmax;
    if (go0 && go1) {
      if (s->sp == STACK_SIZE) {
        atomic_or(status, CLBVH_STATUS_STACK_OVERFLOW);
        return false;
      }
      const bool near0 = entry0 <= entry1;
      s->stack[s->sp++] = near0 ? c0 + 1u : c0;
      s->node = near0 ? c0 : c0 + 1u;
      return true;
    }
    if (go0 || go1) {
      s->node = go0 ? c0 : c0 + 1u;
      return true;
    }
  }
  if (s->sp == 0) return false;
  s->node = s->stack[--s->sp];
  return true;
}

inline void traverse_implicit_ray(uint i, __global const float8* rays, const OibvhTree* tree,
                                  __global const float* tris, __global const uint* order, bool any,
                                  __global uint* status, Traversal* s) {
  TraceRay ray;
  // The root is implicit index 0; a tree of one leaf holds all n primitives in it.
  const uint root_count = tree->shape.leaf_level == 0u ? tree->shape.n : 0u;
  if (!traversal_start(rays[i], &ray, s, tris, order, 0u, root_count, any)) return;
  while (traverse_implicit_visit(&ray, s, tree, tris, order, any, status)) {
  }
}

// traverse_stack_implicit_closest
// Index space: one work-item per ray, global size rounded up to the local size; work-items
//   at or past ray_count do nothing.
// In:  [0] rays, [1] ray_count (as traverse_stack_closest), [2] boxes (the implicit tree's,
//      memory order: 6 floats per real node, or 6 bytes with CLBVH_OIBVH_QUANTIZED), [3] tris,
//      [4] order (as traverse_stack_closest), [5] shape (OibvhShape, n >= 1), [6] frames (the
//      frame records; quantised only, else unused), [7] at (OibvhFrames of the shape).
// Out: [8] hits, [9] status, [10] counters (CLBVH_STATS only), as traverse_stack_closest.
__kernel void traverse_stack_implicit_closest(__global const float8* rays, uint ray_count,
                                              __global const float* boxes,
                                              __global const float* tris,
                                              __global const uint* order, OibvhShape shape,
                                              __global const uint4* frames, OibvhFrames at,
                                              __global float4* hits,
                                              __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  Traversal s;
  traverse_implicit_ray(i, rays, &tree, tris, order, false, status, &s);
  hits[i] = hit_record(&s.hit);
  WRITE_COUNTERS(i, s);
}

// traverse_stack_implicit_any
// Index space and inputs [0]-[7] as traverse_stack_implicit_closest; the search stops at the
// first hit within [tmin, tmax].
// Out: [8] occluded (uchar: 1 hit, 0 none), [9] status, [10] counters as above.
__kernel void traverse_stack_implicit_any(__global const float8* rays, uint ray_count,
                                          __global const float* boxes, __global const float* tris,
                                          __global const uint* order, OibvhShape shape,
                                          __global const uint4* frames, OibvhFrames at,
                                          __global uchar* occluded,
                                          __global uint* status STATS_ARG) {
  const uint i = get_global_id(0);
  if (i >= ray_count) return;
  const OibvhTree tree = {boxes, frames, shape, at};
  Traversal s;
  traverse_implicit_ray(i, rays, &tree, tris, order, true, status, &s);
  occluded[i] = s.hit.prim != CLBVH_INVALID ? 1 : 0;
  WRITE_COUNTERS(i, s);
}
