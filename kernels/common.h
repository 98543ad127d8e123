// Device helpers shared by every program: one copy of the bit tricks and geometry math.
// Prepended to every .cl file after types.h.
#ifndef CLBVH_COMMON_H
#define CLBVH_COMMON_H

// Intersection and box math must not be contracted into FMAs: PoCL fuses a*b - c*d otherwise,
// which breaks the exact negation the watertight edge test relies on.
#pragma OPENCL FP_CONTRACT OFF

// Count trailing zeros: ctz is an OpenCL C 2.0 built-in, so OpenCL C 1.2 builds it from
// popcount; both give 32 / 64 for a zero argument.
#if __OPENCL_C_VERSION__ >= 200
#define clbvh_ctz32(x) ctz(x)
#define clbvh_ctz64(x) ctz(x)
#else
inline uint clbvh_ctz32(uint x) { return popcount((x & (0u - x)) - 1u); }
inline ulong clbvh_ctz64(ulong x) { return popcount((x & (0ul - x)) - 1ul); }
#endif

// a - b, or 0 where b > a. Written as a - min(a, b) rather than a > b ? a - b : 0: clang folds
// the select form into llvm.usub.sat, an intrinsic that Oclgrind's interpreter does not
// implement, and a kernel whose call graph reaches it fails to create there; min() stays a
// built-in call until the implementation's library is linked (PoCL's traversal kernels compile
// to the same machine code either way).
inline uint clbvh_sub_sat(uint a, uint b) { return a - min(a, b); }

// For the functions of the traversal loops. PoCL 3.1 keeps them out of line (a call per node
// visit with the traversal state passed through memory); forcing the ray setup, slab and
// triangle tests inline measured 1.05x (stack) and 1.13x (stackless) the MRays/s on bunny and
// sponza, same run, identical hits; the stackless visit and start too (traverse_bk.cl) gave
// the stackless kernel its lead over the stack kernel, but not its backtracking (slower); the
// implicit trees' visits (traverse_stack.cl, traverse_bk.cl) 1.13-1.32x on bunny and sibenik,
// exact and quantised boxes, both traversals (same-process A/B, identical hits).
#define CLBVH_INLINE inline __attribute__((always_inline))

// Division rounded to nearest on every device, so that 1/d, the triangle test's t, u, v and the
// Morton and binning scales equal the CPU references bit for bit. OpenCL 1.2 lets '/' be 2.5 ulp
// off unless the program is built with -cl-fp32-correctly-rounded-divide-sqrt, which only
// devices reporting CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT accept (Mesa's Rusticl does not). There
// the host defines CLBVH_DIVIDE_FIXUP and the quotient q is moved by whole ulps towards the
// smaller exact residual |fma(-q, b, a)| = |b| |a / b - q| (Markstein 2000, "IA-64 and
// Elementary Functions", ch. 8): three steps cover 2.5 ulp, and a quotient of two floats is
// never a midpoint between floats, so the smallest residual is the rounded quotient. NaN and
// infinite quotients give NaN residuals and stay as they are.
#ifdef CLBVH_DIVIDE_FIXUP
#define CLBVH_DIVIDE_STEP(T, q, a, b)                           \
  do {                                                          \
    const T up_ = nextafter(q, (T)(INFINITY));                  \
    const T down_ = nextafter(q, (T)(-INFINITY));               \
    const T here_ = fabs(fma(-(q), b, a));                      \
    const T above_ = fabs(fma(-up_, b, a));                     \
    const T below_ = fabs(fma(-down_, b, a));                   \
    q = select(q, up_, above_ < here_);                         \
    q = select(q, down_, (below_ < here_) & (above_ >= here_)); \
  } while (0)
#define CLBVH_DIVIDE(T, a, b)    \
  T q = (a) / (b);               \
  CLBVH_DIVIDE_STEP(T, q, a, b); \
  CLBVH_DIVIDE_STEP(T, q, a, b); \
  CLBVH_DIVIDE_STEP(T, q, a, b); \
  return q
#else
#define CLBVH_DIVIDE(T, a, b) return (a) / (b)
#endif
CLBVH_INLINE float clbvh_div(float a, float b) { CLBVH_DIVIDE(float, a, b); }
CLBVH_INLINE float3 clbvh_div3(float3 a, float3 b) { CLBVH_DIVIDE(float3, a, b); }
CLBVH_INLINE float4 clbvh_div4(float4 a, float4 b) { CLBVH_DIVIDE(float4, a, b); }
CLBVH_INLINE float8 clbvh_div8(float8 a, float8 b) { CLBVH_DIVIDE(float8, a, b); }

// +0 for either zero: the hit's t, u and v never carry the sign of a zero, which a compiler that
// does not keep signed zeros may flip (Mesa 22.3's gave u = -0 for a ray through a vertex where
// the oracle has +0). lib/oracle.cpp does the same.
CLBVH_INLINE float clbvh_plus_zero(float x) { return x == 0.0f ? 0.0f : x; }
CLBVH_INLINE float4 clbvh_plus_zero4(float4 x) {
  return select(x, (float4)(0.0f), x == (float4)(0.0f));
}
CLBVH_INLINE float8 clbvh_plus_zero8(float8 x) {
  return select(x, (float8)(0.0f), x == (float8)(0.0f));
}

// Whether any lane of a comparison result is set (any() of OpenCL C, spelled out).
inline bool any_lanes4(int4 m) { return (m.s0 | m.s1 | m.s2 | m.s3) != 0; }
inline bool any_lanes8(int8 m) {
  return (m.s0 | m.s1 | m.s2 | m.s3 | m.s4 | m.s5 | m.s6 | m.s7) < 0;
}

// The triangle test and the ray frame, written once for the kernels and the CPU oracle, and
// the slab test's distances, written once for every traversal's layout.
#include "math/slab.h"
#include "math/watertight.h"

// A vertex of the packed float[3] array (glm::vec3 on the host is 12 bytes, float3 is 16).
inline float3 load_vertex(__global const float* vertices, uint index) {
  return vload3(index, vertices);
}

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

// x moved `ulps` units in the last place away from zero: madmann91/bvh's add_ulp_magnitude
// (src/bvh/v2/utils.h). Infinities and NaN stay as they are, and a finite value never steps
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

// Handshake mailboxes of the bottom-up builds (apetrei_build, hlbvh_finish): at each node the
// first of its two children to arrive leaves its box and figures there and stops, the second
// takes them and goes on (Apetrei 2014, section 3). Every child puts its words (mail_put), then
// mail_publish, then the exchange on the parent's flag; the second arrival calls mail_acquire,
// takes its sibling's words (mail_take) and empties its own box (mail_clear) and the flag
// (flag_reset), so that every word holds CLBVH_INVALID (the empty mark) again when the kernel
// ends.
//
// By default the words travel through atomics, each on its own. OpenCL 1.2 promises nothing
// about when a plain store of one work-group becomes visible to another within a kernel, and
// its atomics are relaxed: the flag exchange orders nothing around it. So the put is an
// atomic_xchg and so is the take, which leaves the empty mark behind. A word may still be on
// its way when the flag says the sibling came first (nothing orders two atomics to different
// addresses), so a take that finds the empty mark retries; the put it waits for was issued
// before the sibling's flag exchange, so it needs no further step of the sibling's to arrive.
// No value put is CLBVH_INVALID: boxes and costs are finite floats (all ones is a NaN), counts
// stay below 2^32 - 1. No mem_fence: Mesa 22.3's Rusticl turns mem_fence into a work-group
// barrier (tests/repro/rusticl_mem_fence_loop.cl), which in a loop whose trip count differs
// between work-items stops them early.
//
// CLBVH_FENCED_HANDSHAKE (the host sets it for CPU-shaped kernels on PoCL, where the atomic
// words cost most: each locked instruction waits for the stores before it): plain stores, a
// mem_fence before the exchange and after it, volatile loads, and no emptying. That relies on what
// OpenCL 1.2 leaves open, a coherent memory and fences that order plain accesses for other
// work-groups too, which holds on x86 under PoCL (the fence stops the compiler, x86 keeps stores in
// order).
#if CLBVH_FENCED_HANDSHAKE
#define mail_publish() mem_fence(CLK_GLOBAL_MEM_FENCE)
#define mail_acquire() mem_fence(CLK_GLOBAL_MEM_FENCE)

CLBVH_INLINE void mail_put(__global uint* box, uint word, uint value) { box[word] = value; }

CLBVH_INLINE void flag_reset(__global uint* flag) { *flag = CLBVH_INVALID; }

CLBVH_INLINE uint mail_take(__global uint* box, uint word) {
  return ((volatile __global uint*)box)[word];
}

// Nothing to empty: the fenced form never looks for the empty mark, and the host compiles
// every program of a context in one form.
CLBVH_INLINE void mail_clear(__global uint* box, uint words) {}
#else
#define mail_publish()
#define mail_acquire()

CLBVH_INLINE void mail_put(__global uint* box, uint word, uint value) {
  atomic_xchg(&box[word], value);
}

// A plain store to a word that another work-item exchanged in this kernel is a data race in
// OpenCL 1.2 (whose atomics order nothing), so the flag is emptied by an exchange too.
CLBVH_INLINE void flag_reset(__global uint* flag) { atomic_xchg(flag, CLBVH_INVALID); }

CLBVH_INLINE uint mail_take(__global uint* box, uint word) {
  uint value = atomic_xchg(&box[word], CLBVH_INVALID);
  while (value == CLBVH_INVALID) value = atomic_xchg(&box[word], CLBVH_INVALID);
  return value;
}

// Empties the second arrival's own box, which the sibling never takes: plain stores, read only
// by the next build's kernel.
CLBVH_INLINE void mail_clear(__global uint* box, uint words) {
  for (uint i = 0; i < words; ++i) box[i] = CLBVH_INVALID;
}
#endif

// --- Build helpers: the SAH's areas and the clusters of sorted keys ----------------------

// Surface area of a box in units of the scene's largest extent (`scale` = 1 / that extent), so
// that scenes of size 1e30 or 1e-30 neither overflow nor underflow; the SAH cost is a ratio of
// areas and the collapse decisions compare costs, so neither depends on the unit.
// max, not fmax: the corners are finite (validate) or an empty box's +-inf, never NaN, so the
// NaN handling of fmax would only cost time.
inline float box_area(float3 lo, float3 hi, float scale) {
  const float3 e = max(hi - lo, (float3)(0.0f)) * scale;
  return 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x);
}

// 1 / the scene's largest extent (1 for a flat or empty scene, FLT_MAX where it overflows).
inline float area_scale(__global const SceneBounds* bounds) {
  const float3 e = vload3(0, bounds->scene_hi) - vload3(0, bounds->scene_lo);
  const float m = fmax(fmax(e.x, e.y), e.z);
  const float s = m > 0.0f ? clbvh_div(1.0f, m) : 1.0f;
  return isinf(s) ? FLT_MAX : s;
}

// Whether sorted position k (k < n - 1) of the sorted Morton keys (uint, or ulong when `wide`)
// ends a cluster (HLBVH, Apetrei's clustered build): the prefixes key >> shift of k and
// k + 1 differ. A shift of the code width (30 or 63) leaves no prefix, so no position does.
inline bool cluster_end_at(__global const uint* keys, uint wide, uint shift, ulong k) {
  if (wide) {
    __global const ulong* keys64 = (__global const ulong*)keys;
    return (keys64[k] >> shift) != (keys64[k + 1] >> shift);
  }
  return (keys[k] >> shift) != (keys[k + 1] >> shift);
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
// a NaN whatever the device's fmin/fmax do (they drop NaN too, research/pocl.md section 9, but
// cost 20% more traversal time on PoCL 3.1, measured). So the slab of an axis with a +-0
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

// --- The closest hit so far (kernels/traverse_stack.cl, kernels/traverse_bk.cl) ------------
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

// --- Ostensibly-implicit trees (kernels/oibvh.cl; the index map is in types.h) ---------------

// Box of memory index m of an implicit tree: 6 floats per node, lo.xyz then hi.xyz.
inline void oibvh_load_box(__global const float* boxes, uint m, float3* lo, float3* hi) {
  *lo = vload3(2 * (size_t)m, boxes);
  *hi = vload3(2 * (size_t)m + 1, boxes);
}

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

// The sorted positions of leaf `leaf` (implicit index) of an implicit tree: first and count.
inline uint oibvh_leaf_first(OibvhShape s, uint leaf) { return oibvh_first_prim(s, leaf); }
inline uint oibvh_leaf_count(OibvhShape s, uint leaf) {
  return oibvh_end_prim(s, leaf) - oibvh_first_prim(s, leaf);
}

#endif  // CLBVH_COMMON_H
