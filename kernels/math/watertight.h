// The watertight ray/triangle test (Woop, Benthin, Wald 2013, "Watertight Ray/Triangle
// Intersection", JCGT 2(1)) for the kernels and for the CPU oracle alike: the ray's frame
// (watertight_frame) and the per-triangle test (watertight_hit, watertight_hit4,
// watertight_hit8 in math/watertight_lanes.h). Compiles as OpenCL C and as C++ (math/shared.h).
#ifndef CLBVH_MATH_WATERTIGHT_H
#define CLBVH_MATH_WATERTIGHT_H

#include "shared.h"

CLBVH_MATH_BEGIN

// Division and +0 per lane type. OpenCL C: clbvh_div* and clbvh_plus_zero* of common.h (the
// division rounded to nearest on every device); C++: '/' rounds to nearest.
#ifdef __OPENCL_C_VERSION__
#define CLBVH_DIV1(a, b) clbvh_div(a, b)
#define CLBVH_PLUS_ZERO1(x) clbvh_plus_zero(x)
#else
CLBVH_SHARED_FN float clbvh_div(float a, float b) { return a / b; }
CLBVH_SHARED_FN float clbvh_plus_zero(float x) { return x == 0.0f ? 0.0f : x; }
#define CLBVH_DIV1(a, b) clbvh_div(a, b)
#define CLBVH_PLUS_ZERO1(x) clbvh_plus_zero(x)
#endif

// The ray's frame, from its direction d, per ray:
//   kz = 0; if (|d.y| > |d[kz]|) kz = 1; if (|d.z| > |d[kz]|) kz = 2   (ties: lowest axis)
//   kx = kz + 1 mod 3; ky = kx + 1 mod 3; if (d[kz] < 0) swap(kx, ky)  (keeps the winding)
//   sx = d[kx] / d[kz];  sy = d[ky] / d[kz];  sz = 1 / d[kz]
// Written through pointers: a returned struct becomes a noalias sret pointer in clang, whose
// inlining leaves a call Oclgrind 21.10 cannot run.
CLBVH_SHARED_FN void watertight_frame(float dx, float dy, float dz, int* kx, int* ky, int* kz,
                                      float* sx, float* sy, float* sz) {
  const float d[3] = {dx, dy, dz};
  int z = 0;
  if (CLBVH_FABS(d[1]) > CLBVH_FABS(d[z])) z = 1;
  if (CLBVH_FABS(d[2]) > CLBVH_FABS(d[z])) z = 2;
  int x = z == 2 ? 0 : z + 1;
  int y = x == 2 ? 0 : x + 1;
  if (d[z] < 0.0f) {
    const int swap = x;
    x = y;
    y = swap;
  }
  *kx = x;
  *ky = y;
  *kz = z;
  *sx = CLBVH_DIV1(d[x], d[z]);
  *sy = CLBVH_DIV1(d[y], d[z]);
  *sz = CLBVH_DIV1(1.0f, d[z]);
}

// One ray against one triangle: int, 1 on a hit.
#define CLBVH_WT_T float
#define CLBVH_WT_M int
#define CLBVH_WT_NAME(n) n
#define CLBVH_WT_SELECT(a, b, m) ((m) ? (b) : (a))
#define CLBVH_WT_ANY(m) ((m) != 0)
#define CLBVH_WT_DIV(a, b) CLBVH_DIV1(a, b)
#define CLBVH_WT_PLUS_ZERO(x) CLBVH_PLUS_ZERO1(x)
#include "watertight_lanes.h"

#ifdef __OPENCL_C_VERSION__
// Lanes of 4 and of 8: comparisons give -1 per true lane, select picks by the sign bit.
#define CLBVH_WT_T float4
#define CLBVH_WT_M int4
#define CLBVH_WT_SELECT(a, b, m) select(a, b, m)
#define CLBVH_WT_NAME(n) n##4
#define CLBVH_WT_ANY(m) any_lanes4(m)
#define CLBVH_WT_DIV(a, b) clbvh_div4(a, b)
#define CLBVH_WT_PLUS_ZERO(x) clbvh_plus_zero4(x)
#include "watertight_lanes.h"

#define CLBVH_WT_T float8
#define CLBVH_WT_M int8
#define CLBVH_WT_SELECT(a, b, m) select(a, b, m)
#define CLBVH_WT_NAME(n) n##8
#define CLBVH_WT_ANY(m) any_lanes8(m)
#define CLBVH_WT_DIV(a, b) clbvh_div8(a, b)
#define CLBVH_WT_PLUS_ZERO(x) clbvh_plus_zero8(x)
#include "watertight_lanes.h"
#endif

CLBVH_MATH_END

#endif  // CLBVH_MATH_WATERTIGHT_H
