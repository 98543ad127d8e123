// The traversal state of one ray of the stack traversals (trace/stack.cl over the binary
// trees, trace/implicit_stack.cl over the implicit ones) and its start: the closest hit so far,
// the node to visit next and a private stack of node indices.
//
// STACK_SIZE (a build-time define set by the host, default 64): entries of the private stack;
// trace/stack.cl says how the host chooses it.
#ifndef CLBVH_TRACE_STACK_H
#define CLBVH_TRACE_STACK_H

#include "hit.h"

#ifndef STACK_SIZE
#define STACK_SIZE 64
#endif

// The traversal state of one ray.
typedef struct Traversal {
  RayHit hit;  // the closest hit so far (hit.h)
  uint node;   // the internal node to visit next
  uint sp;     // entries on the stack
#if CLBVH_STATS
  uint visits;  // internal nodes fetched
#endif
  uint stack[STACK_SIZE];  // internal nodes still to visit, the top at sp - 1
} Traversal;

inline void traversal_init(Traversal* s, float tmax) {
  ray_hit_init(&s->hit, tmax);
  s->node = CLBVH_INVALID;
  s->sp = 0;
#if CLBVH_STATS
  s->visits = 0;
#endif
}

// Sets up ray i: loads it, tests a leaf root at once. Returns true when internal nodes remain
// to visit (s->node is the root).
CLBVH_INLINE bool traversal_start(float8 r, TraceRay* ray, Traversal* s, __global const float* tris,
                                  __global const uint* order, uint root, uint root_count,
                                  bool any) {
  traversal_init(s, r.s7);
  if (!ray_is_valid(r.s012, r.s3, r.s456, r.s7) || root == CLBVH_INVALID) return false;
  make_trace_ray(r, ray);
  if (root_count > 0) {
    intersect_leaf(ray, &s->hit, tris, order, root, root_count, any);
    return false;
  }
  s->node = root;
  return true;
}

#endif  // CLBVH_TRACE_STACK_H
