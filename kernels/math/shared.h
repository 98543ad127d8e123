// The common subset of OpenCL C and C++ that the math headers of this folder are written in:
// each of them compiles into the kernels (expanded by the host, which resolves their quoted
// includes) and into the CPU references (lib/oracle.cpp), so that both run the same
// operations in the same order and agree bit for bit by construction.
//
// What a header here may use: float and int scalars, the operators, the CLBVH_* helpers below,
// and OpenCL's vector types only inside `#ifdef __OPENCL_C_VERSION__`. Every operation rounds
// once: contraction into fma is off for OpenCL C (common.h) and for the C++ files that include
// these headers (-ffp-contract=off, see lib/oracle.cpp).
#ifndef CLBVH_MATH_SHARED_H
#define CLBVH_MATH_SHARED_H

#ifdef __OPENCL_C_VERSION__
#define CLBVH_MATH_BEGIN
#define CLBVH_MATH_END
// Forced inline in the kernels (PoCL keeps the traversal's helpers out of line otherwise, a
// call per node visit with the state passed through memory).
#define CLBVH_SHARED_FN inline __attribute__((always_inline))
#define CLBVH_FMA(a, b, c) fma(a, b, c)
#define CLBVH_FABS(x) fabs(x)
#define CLBVH_FMAX(a, b) fmax(a, b)
#define CLBVH_ILOGB(a) ilogb(a)
#define CLBVH_AS_FLOAT(x) as_float(x)
#define CLBVH_POPCOUNT(x) popcount(x)
#define CLBVH_CLZ(x) clz(x)
#else
#include <bit>
#include <cmath>
#include <cstdint>
#define CLBVH_MATH_BEGIN namespace clbvh::math {
#define CLBVH_MATH_END }
#define CLBVH_SHARED_FN inline
// std::fma's float overload: an unqualified fma on floats may pick C's double fma, whose
// result rounded to float can differ from a single float rounding (the others likewise).
#define CLBVH_FMA(a, b, c) std::fma(a, b, c)
#define CLBVH_FABS(x) std::fabs(x)
#define CLBVH_FMAX(a, b) std::fmax(a, b)
#define CLBVH_ILOGB(a) std::ilogb(a)
#define CLBVH_AS_FLOAT(x) std::bit_cast<float>(static_cast<std::uint32_t>(x))
#define CLBVH_POPCOUNT(x) static_cast<std::uint32_t>(std::popcount(x))
#define CLBVH_CLZ(x) static_cast<std::uint32_t>(std::countl_zero(x))
#endif

#endif  // CLBVH_MATH_SHARED_H
