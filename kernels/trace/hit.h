// The closest hit so far of one ray, the leaf test that updates it and the record written
// back (clbvh::Hit), with the statistics variant's counters (CLBVH_STATS). Included by every
// traversal program (trace/*.cl).
#ifndef CLBVH_TRACE_HIT_H
#define CLBVH_TRACE_HIT_H

#include "ray.h"

// --- The closest hit so far (trace/*.cl) ------------------------------------------------
//
// Tie rule of the closest hit, as ref::trace_brute: the smallest t; among triangles hit at
// exactly that t (+0 == -0), the smallest caller triangle index (order[]). Miss record, as
// ref::kNoHit: t = +inf, u = v = 0, prim = 0xFFFFFFFF (clbvh::kMiss), for valid rays that hit
// nothing and for invalid rays (ray_is_valid) alike.

#ifndef CLBVH_STATS
#define CLBVH_STATS 0
#endif
// The statistics variant (CLBVH_STATS 1) counts into its traversal state (`visits` there,
// `hit.tests` here), takes one more kernel argument and writes both per ray.
#if CLBVH_STATS
#define STATS_COUNT(x) (++(x))
#define STATS_ARG , __global uint* counters
#define WRITE_COUNTERS(i, s) vstore2((uint2)((s).visits, (s).hit.tests), (i), counters)
#else
#define STATS_COUNT(x) ((void)0)
#define STATS_ARG
#define WRITE_COUNTERS(i, s) ((void)0)
#endif

typedef struct RayHit {
  float t;         // closest hit so far; starts at the ray's tmax
  float u, v;      // its barycentrics
  uint prim;       // its caller triangle index, CLBVH_INVALID while none
  float box_tmax;  // t widened for the box test (box_widen_up)
#if CLBVH_STATS
  uint tests;  // ray/triangle tests
#endif
} RayHit;

inline void ray_hit_init(RayHit* h, float tmax) {
  h->t = tmax;
  h->box_tmax = box_widen_up(tmax);
  h->u = 0.0f;
  h->v = 0.0f;
  h->prim = CLBVH_INVALID;
#if CLBVH_STATS
  h->tests = 0;
#endif
}

// Tests the triangles at sorted positions first .. first + count - 1. Closest hit: keeps the
// nearest (the tie rule above) and returns false. Any hit: returns true at the first hit.
CLBVH_INLINE bool intersect_leaf(const TraceRay* ray, RayHit* h, __global const float* tris,
                                 __global const uint* order, uint first, uint count, bool any) {
  for (uint k = 0; k < count; ++k) {
    const uint pos = first + k;
    __global const float* tv = tris + 9 * (size_t)pos;
    const float3 a = vload3(0, tv);
    const float3 b = vload3(1, tv);
    const float3 c = vload3(2, tv);
    float t, u, v;
    STATS_COUNT(h->tests);
    if (intersect_triangle(ray, a, b, c, h->t, &t, &u, &v)) {
      if (any) {
        h->prim = order[pos];
        return true;
      }
      // t <= h->t here, so this is "nearer, or as near with a smaller index".
      const uint prim = order[pos];
      if (t < h->t || prim < h->prim) {
        h->t = t;
        h->box_tmax = box_widen_up(t);
        h->u = u;
        h->v = v;
        h->prim = prim;
      }
    }
  }
  return false;
}

// The closest-hit record of the ray (clbvh::Hit as float4: t, u, v, prim as uint bits).
inline float4 hit_record(const RayHit* h) {
  return h->prim == CLBVH_INVALID ? (float4)(INFINITY, 0.0f, 0.0f, as_float(CLBVH_INVALID))
                                  : (float4)(h->t, h->u, h->v, as_float(h->prim));
}

#endif  // CLBVH_TRACE_HIT_H
