// The rays as the traversal kernels see them and the box and triangle tests of one ray: the
// validity rule, the per-ray constants of the robust slab test (Ize 2013, "Robust BVH Ray
// Traversal", JCGT 2(2)) and of the watertight triangle test (Woop, Benthin, Wald 2013,
// "Watertight Ray/Triangle Intersection", JCGT 2(1)), the one- and two-box slab tests and the
// fetch of a binary node. Included by every traversal program (trace/*.cl).
#ifndef CLBVH_TRACE_RAY_H
#define CLBVH_TRACE_RAY_H

// --- Rays ------------------------------------------------------------------------------------
//
// A ray as the host stores it (clbvh::Ray, 32 bytes): origin.xyz, tmin, dir.xyz, tmax; kernels
// read it as one float8.

// Whether a ray can hit anything. A ray misses everything by definition (it is not an error)
// when origin, dir, tmin or tmax holds a NaN, when an origin or dir component is infinite, when
// dir == 0 (any signs of zero), or when tmin > tmax. Infinite tmin and tmax are fine (tmax =
// +inf is the usual "no limit"). The same rule as ref::is_degenerate in lib/oracle.cpp.
inline bool ray_is_valid(float3 org, float tmin, float3 dir, float tmax) {
  const int3 finite = isfinite(org) & isfinite(dir);
  if (!(finite.x & finite.y & finite.z)) return false;
  if (isnan(tmin) || isnan(tmax)) return false;
  if (dir.x == 0.0f && dir.y == 0.0f && dir.z == 0.0f) return false;
  return tmin <= tmax;
}

// x moved `ulps` units in the last place away from zero: after madmann91/bvh's
// add_ulp_magnitude. Infinities and NaN stay as they are, and a finite value never steps
// past infinity into the NaN encodings.
inline float add_ulp_magnitude(float x, uint ulps) {
  const uint bits = as_uint(x);
  const uint magnitude = bits & 0x7fffffffu;
  if (magnitude >= 0x7f800000u) return x;
  return as_float((bits & 0x80000000u) | min(magnitude + ulps, 0x7f800000u));
}

// x moved `ulps` units in the last place towards zero (stopping at zero). Infinities and NaN
// stay as they are: a zero direction component keeps its infinite reciprocal.
inline float sub_ulp_magnitude(float x, uint ulps) {
  const uint bits = as_uint(x);
  const uint magnitude = bits & 0x7fffffffu;
  if (magnitude >= 0x7f800000u) return x;
  return as_float((bits & 0x80000000u) | clbvh_sub_sat(magnitude, ulps));
}

// The box test's interval is the triangle test's widened by a relative 2^-20 (4-8 ulps) at
// each end. A triangle lying on its box's boundary (a wall's flat box, a vertex at a box
// corner) is hit at a t that rounds independently of the box's entry distance, so without the
// slack a box entered at tnear = t + 1 ulp is culled against a closest hit at t, or at the
// ray's own tmax = t: the triangle in it is then lost where the oracle finds it, which matters
// most for ties at equal t (won by the smaller index). The slack only costs a few more box
// visits; the triangle test still checks the exact interval.
// (Infinities stay: inf - inf * 2^-20 would be NaN.)
inline float box_widen_up(float t) {
  const float slack = fabs(t) * 0x1p-20f;
  return isinf(t) ? t : t + slack;
}
inline float box_widen_down(float t) {
  const float slack = fabs(t) * 0x1p-20f;
  return isinf(t) ? t : t - slack;
}

// What traversal needs of a ray, computed once per ray by make_trace_ray.
typedef struct TraceRay {
  float3 org;       // origin
  float3 inv;       // 1 / dir per axis, correctly rounded (+-inf for a +-0 component)
  float3 inv_far;   // inv 2 ulps larger in magnitude: far planes at t >= 0 (Ize 2013)
  float3 inv_back;  // inv 2 ulps smaller in magnitude: far planes at t < 0 (behind the origin)
  int3 neg;         // sign bit of inv per axis (in the MSB): pick the near and far planes
  float3 shear;     // watertight test: sx, sy, sz (see make_trace_ray)
  uint4 perm;       // watertight test: kx, ky, kz, 3 (a shuffle mask of float4)
  float tmin;       // lower end of the ray's interval, included
  float tmax;       // upper end of the ray's interval, included
  float box_tmin;   // tmin widened for the box test (box_widen_down)
} TraceRay;

// The per-ray constants of both tests. Only meaningful for a valid ray (ray_is_valid).
//
// Slab test (Ize 2013, "Robust BVH Ray Traversal", JCGT 2(2); madmann91/bvh node.h
// intersect_robust): inv = 1 / dir, correctly rounded (the host builds with
// -cl-fp32-correctly-rounded-divide-sqrt where the device supports it), and for the far planes
// the same reciprocal 2 ulps larger in magnitude (madmann91's pad_inv_dir) so that rounding
// cannot make a touched box look missed. That widening moves a far distance up only where it
// is positive; behind the origin (tmin < 0) the reciprocal 2 ulps smaller in magnitude does.
//
// Watertight triangle test: the frame of watertight_frame (math/watertight.h).
// Written through a pointer rather than returned: clang passes a returned struct through a
// noalias sret pointer, and inlining that (always_inline inlines even at -cl-opt-disable, which
// Oclgrind's interactive mode builds with) leaves an llvm.experimental.noalias.scope.decl call
// that Oclgrind's interpreter does not implement. apetrei_merge does the same.
CLBVH_INLINE void make_trace_ray(float8 r, TraceRay* ray) {
  ray->org = r.s012;
  ray->tmin = r.s3;
  const float3 dir = r.s456;
  ray->tmax = r.s7;
  ray->box_tmin = box_widen_down(ray->tmin);
  ray->inv = clbvh_div3((float3)(1.0f), dir);
  ray->inv_far = (float3)(add_ulp_magnitude(ray->inv.x, 2u), add_ulp_magnitude(ray->inv.y, 2u),
                          add_ulp_magnitude(ray->inv.z, 2u));
  // A nonzero component below 2^-128 in magnitude (a denormal) has a reciprocal beyond
  // FLT_MAX, which rounds to +-inf as a +-0 component's does: the slabs of that axis would
  // then read as never entered and cull boxes the ray reaches at large t (found by
  // tests/stability_test.cpp, PrecisionHugeAndDenormalDirections). For the near planes and
  // the far planes behind the origin, +-FLT_MAX is below the true magnitude, i.e. the
  // conservative side; inv_far stays +-inf (above it). An exact +-0 keeps +-inf everywhere.
  const float3 overflowed_inv = copysign((float3)(FLT_MAX), ray->inv);
  const int3 overflowed = isinf(ray->inv) & (dir != (float3)(0.0f));
  ray->inv = select(ray->inv, overflowed_inv, overflowed);
  ray->inv_back = (float3)(sub_ulp_magnitude(ray->inv.x, 2u), sub_ulp_magnitude(ray->inv.y, 2u),
                           sub_ulp_magnitude(ray->inv.z, 2u));
  ray->neg = as_int3(ray->inv);

  int kx, ky, kz;
  float sx, sy, sz;
  watertight_frame(dir.x, dir.y, dir.z, &kx, &ky, &kz, &sx, &sy, &sz);
  ray->shear = (float3)(sx, sy, sz);
  ray->perm = (uint4)((uint)kx, (uint)ky, (uint)kz, 3u);
}

// --- Boxes -----------------------------------------------------------------------------------

// The robust slab test (Ize 2013) of the box [lo, hi] against the ray on [tmin, tmax] (the
// caller's widened interval, see above). Per axis the near and far planes are chosen by the
// sign bit of inv, so a -0 direction component reads its planes in the same order as its
// reciprocal -inf does (the tinybvh #282 bug). Then
//   tn = (near - org) * inv,  tf = (far - org) * (inv_far, or inv_back where tf < 0),
//   tnear = max(tnear, tn), tfar = min(tfar, tf), starting from [tmin, tmax],
// and the box is hit iff tnear <= tfar; *entry receives tnear. The max and min are written
// `tn > tnear ? tn : tnear`: a comparison with NaN is false, so the running interval survives
// a NaN whatever the device's fmin/fmax do (they drop NaN too, but cost traversal time on PoCL;
// docs/DECISIONS.md). So the slab of an axis with a +-0
// direction component whose origin lies exactly on one of its planes (0 * inf = NaN)
// constrains nothing: such a box counts as hit, the conservative answer.
CLBVH_INLINE bool intersect_box(const TraceRay* ray, float3 lo, float3 hi, float tmin, float tmax,
                                float* entry) {
  float3 tn, tf;
  slab_distances3(lo, hi, ray->org, ray->inv, ray->inv_far, ray->inv_back, ray->neg, &tn, &tf);
  float tnear = tmin;
  float tfar = tmax;
  tnear = tn.x > tnear ? tn.x : tnear;
  tnear = tn.y > tnear ? tn.y : tnear;
  tnear = tn.z > tnear ? tn.z : tnear;
  tfar = tf.x < tfar ? tf.x : tfar;
  tfar = tf.y < tfar ? tf.y : tfar;
  tfar = tf.z < tfar ? tf.z : tfar;
  *entry = tnear;
  return tnear <= tfar;
}

// The 8-wide vector (a, b) as one shuffle: the IR that (float8)(a, b) has once optimised,
// without the two shuffles with undefined lanes that it is unoptimised, on which Oclgrind
// 21.10's uninitialised-value checker dies (tests/repro/README.md).
CLBVH_INLINE float8 concat8(float4 a, float4 b) {
#ifdef __clang__
  return __builtin_shufflevector(a, b, 0, 1, 2, 3, 4, 5, 6, 7);
#else
  return (float8)(a, b);
#endif
}
CLBVH_INLINE int8 concat8_int(int4 a, int4 b) {
#ifdef __clang__
  return __builtin_shufflevector(a, b, 0, 1, 2, 3, 4, 5, 6, 7);
#else
  return (int8)(a, b);
#endif
}

// intersect_box for the two children of a node at once, as one 8-wide vector per step (lanes
// 0-2: child 0's axes, 4-6: child 1's; lanes 3 and 7 carry the child words and are ignored):
// the same operations in the same order per lane, so each result equals intersect_box's.
CLBVH_INLINE void intersect_box2(const TraceRay* ray, float4 lo0, float4 hi0, float4 lo1,
                                 float4 hi1, float tmin, float tmax, bool* hit0, bool* hit1,
                                 float* entry0, float* entry1) {
  const float8 lo = concat8(lo0, lo1);
  const float8 hi = concat8(hi0, hi1);
  const float4 org4 = (float4)(ray->org, 0.0f);
  const float4 inv4 = (float4)(ray->inv, 0.0f);
  const float4 far4 = (float4)(ray->inv_far, 0.0f);
  const float4 back4 = (float4)(ray->inv_back, 0.0f);
  const int4 neg4 = (int4)(ray->neg, 0);
  float8 tn, tf;
  slab_distances8(lo, hi, concat8(org4, org4), concat8(inv4, inv4), concat8(far4, far4),
                  concat8(back4, back4), concat8_int(neg4, neg4), &tn, &tf);
  float tnear0 = tmin, tnear1 = tmin, tfar0 = tmax, tfar1 = tmax;
  tnear0 = tn.s0 > tnear0 ? tn.s0 : tnear0;
  tnear1 = tn.s4 > tnear1 ? tn.s4 : tnear1;
  tnear0 = tn.s1 > tnear0 ? tn.s1 : tnear0;
  tnear1 = tn.s5 > tnear1 ? tn.s5 : tnear1;
  tnear0 = tn.s2 > tnear0 ? tn.s2 : tnear0;
  tnear1 = tn.s6 > tnear1 ? tn.s6 : tnear1;
  tfar0 = tf.s0 < tfar0 ? tf.s0 : tfar0;
  tfar1 = tf.s4 < tfar1 ? tf.s4 : tfar1;
  tfar0 = tf.s1 < tfar0 ? tf.s1 : tfar0;
  tfar1 = tf.s5 < tfar1 ? tf.s5 : tfar1;
  tfar0 = tf.s2 < tfar0 ? tf.s2 : tfar0;
  tfar1 = tf.s6 < tfar1 ? tf.s6 : tfar1;
  *entry0 = tnear0;
  *entry1 = tnear1;
  *hit0 = tnear0 <= tfar0;
  *hit1 = tnear1 <= tfar1;
}

// One binary node's fetch and box tests, as traverse_visit and bk_visit make them: the node's
// two BvhChild records as float4 pairs (lo.xyz, ref) and (hi.xyz, count), both boxes tested
// against [ray->box_tmin, box_tmax]. hitN: the box is hit and the child exists (a leaf, or
// an internal node other than CLBVH_INVALID); entryN: its entry distance.
typedef struct NodeVisit {
  uint ref0, count0, ref1, count1;
  float entry0, entry1;
  bool hit0, hit1;
} NodeVisit;

CLBVH_INLINE void visit_node(const TraceRay* ray, __global const float4* nodes, uint index,
                             float box_tmax, NodeVisit* n) {
  __global const float4* node = nodes + 4 * (size_t)index;
  const float4 lo0 = node[0];
  const float4 hi0 = node[1];
  const float4 lo1 = node[2];
  const float4 hi1 = node[3];
  n->ref0 = as_uint(lo0.w);
  n->count0 = as_uint(hi0.w);
  n->ref1 = as_uint(lo1.w);
  n->count1 = as_uint(hi1.w);
  bool box0, box1;
  intersect_box2(ray, lo0, hi0, lo1, hi1, ray->box_tmin, box_tmax, &box0, &box1, &n->entry0,
                 &n->entry1);
  n->hit0 = box0 && (n->count0 != 0 || n->ref0 != CLBVH_INVALID);
  n->hit1 = box1 && (n->count1 != 0 || n->ref1 != CLBVH_INVALID);
}

// --- Triangles -------------------------------------------------------------------------------

// The watertight ray/triangle test (math/watertight.h, the oracle's own): step 1 here,
// translating each vertex to the origin (one rounding per axis) and permuting it into the
// ray's frame with one shuffle (exact), then watertight_hit. On a hit returns true and writes
// t, u, v; otherwise leaves them alone. `tmax` is the upper end to test against (the current
// closest hit, at most ray->tmax).
CLBVH_INLINE bool intersect_triangle(const TraceRay* ray, float3 a, float3 b, float3 c, float tmax,
                                     float* t, float* u, float* v) {
  const float4 pa = shuffle((float4)(a - ray->org, 0.0f), ray->perm);
  const float4 pb = shuffle((float4)(b - ray->org, 0.0f), ray->perm);
  const float4 pc = shuffle((float4)(c - ray->org, 0.0f), ray->perm);
  return watertight_hit(ray->shear.x, ray->shear.y, ray->shear.z, pa.x, pa.y, pa.z, pb.x, pb.y,
                        pb.z, pc.x, pc.y, pc.z, ray->tmin, tmax, 1, t, u, v) != 0;
}

#endif  // CLBVH_TRACE_RAY_H
