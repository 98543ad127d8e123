// An ostensibly-implicit tree (build/oibvh.cl; the index map is in types.h) as the traversal
// kernels read it: the boxes of a node, full or quantised, the test of both children of a node
// against a ray, and the primitives of a leaf. Included by trace/implicit_stack.cl and
// trace/implicit_stackless.cl.
#ifndef CLBVH_TRACE_IMPLICIT_H
#define CLBVH_TRACE_IMPLICIT_H

#include "ray.h"

// An implicit tree as the traversal kernels read it: full-precision boxes, or with
// CLBVH_OIBVH_QUANTIZED 6 bytes per node on the grid of its frame (types.h).
typedef struct OibvhTree {
  __global const float* boxes;   // float[6] per node, or uchar[6] per node when quantised
  __global const uint4* frames;  // frame records (quantised only)
  OibvhShape shape;
  OibvhFrames at;  // where the frame records lie (quantised only)
} OibvhTree;

#ifndef CLBVH_OIBVH_QUANTIZED
#define CLBVH_OIBVH_QUANTIZED 0
#endif

#if CLBVH_OIBVH_QUANTIZED
// The grid of a frame record: origin and step per axis.
inline void oibvh_frame_grid(uint4 frame, float3* origin, float3* step) {
  *origin = as_float3(frame.xyz);
  *step =
      as_float3((uint3)(frame.w & 0xFFu, (frame.w >> 8) & 0xFFu, (frame.w >> 16) & 0xFFu) << 23);
}

// Exact: q * step is a power-of-two multiple of an integer below 2^8 (types.h).
inline float3 oibvh_decode(float3 origin, float3 step, uchar3 q) {
  return origin + convert_float3(q) * step;
}
#endif

// The box of real node i (implicit index) on `level` >= 1 at memory index m.
inline void oibvh_node_box(const OibvhTree* t, uint i, uint level, uint m, float3* lo, float3* hi) {
#if CLBVH_OIBVH_QUANTIZED
  (void)m;
  float3 origin, step;
  oibvh_frame_grid(t->frames[oibvh_frame_record(t->shape, &t->at, i, level)], &origin, &step);
  __global const uchar* q = (__global const uchar*)t->boxes + oibvh_qbox_offset(t->shape, i);
  *lo = oibvh_decode(origin, step, vload3(0, q));
  *hi = oibvh_decode(origin, step, vload3(1, q));
#else
  (void)i;
  (void)level;
  oibvh_load_box(t->boxes, m, lo, hi);
#endif
}

// The children of internal node i (implicit index) of an implicit tree, tested against the
// ray: the traversal kernels' one fetch of both boxes (adjacent in memory; quantised, the 12
// bytes of i's slot on one frame record). The left child, oibvh_left(i), is always real; the right
// one is tested only when real (the right edge of the tree: one compare, no other special
// case). Returns the left child's implicit index; *leaves says whether both are leaves (they
// lie on the same level).
CLBVH_INLINE uint oibvh_test_children(const TraceRay* ray, const OibvhTree* t, uint i,
                                      float box_tmax, bool* hit0, bool* hit1, float* entry0,
                                      float* entry1, bool* leaves) {
  const OibvhShape s = t->shape;
  const uint level = oibvh_level(i) + 1u;
  const uint c0 = oibvh_left(i);
  const bool right_real = c0 + 2u - (1u << level) < oibvh_level_real(s, level);
  float3 lo0, hi0, lo1, hi1;
#if CLBVH_OIBVH_QUANTIZED
  float3 origin, step;
  oibvh_frame_grid(t->frames[oibvh_frame_record(s, &t->at, c0, level)], &origin, &step);
  // Both children's 12 bytes (lo0 hi0 lo1 hi1, 3 each), the slot of node i, as eight and four
  // floats.
  const uint3 words = vload3(oibvh_mem(s, i), (__global const uint*)t->boxes);
  const float8 a = convert_float8(as_uchar8(words.xy));
  const float4 b = convert_float4(as_uchar4(words.z));
  lo0 = origin + a.s012 * step;
  hi0 = origin + a.s345 * step;
  lo1 = origin + (float3)(a.s67, b.s0) * step;
  hi1 = origin + b.s123 * step;
#else
  const uint m0 = c0 - oibvh_virtual_above(s, level);
  oibvh_load_box(t->boxes, m0, &lo0, &hi0);
  if (right_real) oibvh_load_box(t->boxes, m0 + 1u, &lo1, &hi1);
#endif
  *hit0 = intersect_box(ray, lo0, hi0, ray->box_tmin, box_tmax, entry0);
  *hit1 = right_real && intersect_box(ray, lo1, hi1, ray->box_tmin, box_tmax, entry1);
  *leaves = level == s.leaf_level;
  return c0;
}

#endif  // CLBVH_TRACE_IMPLICIT_H
