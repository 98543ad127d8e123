// The traversal state of one ray of the stackless traversals (trace/stackless.cl over the
// binary trees, trace/implicit_stackless.cl over the implicit ones; trace/stackless.cl
// describes the state) and its start.
#ifndef CLBVH_TRACE_STACKLESS_H
#define CLBVH_TRACE_STACKLESS_H

#include "hit.h"

// The traversal state of one ray.
typedef struct BkTraversal {
  RayHit hit;    // the closest hit so far (hit.h)
  uint node;     // the internal node to visit next
  uint pending;  // the deepest postponed node while known to pass its test, else CLBVH_INVALID
  ulong key;     // its key (see the top of the file)
  ulong trail;   // postponed siblings, one bit per level above (see the top of the file)
#if CLBVH_STATS
  uint visits;  // internal nodes fetched
#endif
} BkTraversal;

inline void bk_init(BkTraversal* s, float tmax) {
  ray_hit_init(&s->hit, tmax);
  s->node = CLBVH_INVALID;
  s->pending = CLBVH_INVALID;
  s->key = 1;
  s->trail = 0;
#if CLBVH_STATS
  s->visits = 0;
#endif
}

// hit.h's intersect_leaf, left to the compiler to inline or not, as this kernel always had
// it (forced inline at its four call sites, the stackless kernels' code grows;
// docs/DECISIONS.md).
inline bool bk_intersect_leaf(const TraceRay* ray, BkTraversal* s, __global const float* tris,
                              __global const uint* order, uint first, uint count, bool any) {
  return intersect_leaf(ray, &s->hit, tris, order, first, count, any);
}

// Sets up a ray: loads it, tests a leaf root at once. Returns true when internal nodes remain
// to visit (s->node is the root, s->key 1). Forced inline (see bk_visit); the implicit kernels
// share it (inlining it there neither helps nor hurts; docs/DECISIONS.md).
CLBVH_INLINE bool bk_start(float8 r, TraceRay* ray, BkTraversal* s, __global const float* tris,
                           __global const uint* order, uint root, uint root_count, bool any) {
  bk_init(s, r.s7);
  if (!ray_is_valid(r.s012, r.s3, r.s456, r.s7) || root == CLBVH_INVALID) return false;
  make_trace_ray(r, ray);
  if (root_count > 0) {
    bk_intersect_leaf(ray, s, tris, order, root, root_count, any);
    return false;
  }
  s->node = root;
  return true;
}

#endif  // CLBVH_TRACE_STACKLESS_H
