// Device helpers shared by every program: the bit tricks, the correctly rounded division, the
// shared math of math/ and the loads of packed vertices and boxes. Prepended to every .cl file
// after types.h (host/context.cpp, device_source). What one stage alone needs lives next to
// it: build/handshake.h and build/shared.h for the builders, trace/ray.h, trace/hit.h and
// trace/implicit.h for the traversals; bk_hash.h holds the Binder-Keller hash that
// build/bk_hash.cl writes and the stackless traversals read.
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
// visit with the traversal state passed through memory); forced inline, the ray setup, the
// slab and triangle tests and the visits run faster with identical hits, the stackless
// backtracking does not (docs/DECISIONS.md).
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

// Box of memory index m of an implicit tree: 6 floats per node, lo.xyz then hi.xyz.
inline void oibvh_load_box(__global const float* boxes, uint m, float3* lo, float3* hi) {
  *lo = vload3(2 * (size_t)m, boxes);
  *hi = vload3(2 * (size_t)m + 1, boxes);
}

// The sorted positions of leaf `leaf` (implicit index) of an implicit tree: first and count.
inline uint oibvh_leaf_first(OibvhShape s, uint leaf) { return oibvh_first_prim(s, leaf); }
inline uint oibvh_leaf_count(OibvhShape s, uint leaf) {
  return oibvh_end_prim(s, leaf) - oibvh_first_prim(s, leaf);
}

#endif  // CLBVH_COMMON_H
