// The CPU ground truth of the trace kernels: the watertight ray/triangle test of Woop, Benthin
// and Wald in float, and closest-hit and any-hit queries by brute force over every triangle.
//
// The kernels repeat intersect_triangle's operations in the same order (see the formula in
// oracle.cpp), so on a device with correctly rounded division and contraction off their hits
// are bit-identical to these. Everything else here is plain loops, to share no bug with a BVH.
#pragma once

#include <clbvh/clbvh.hpp>
#include <cstdint>
#include <glm/vec3.hpp>
#include <limits>
#include <span>
#include <vector>

namespace clbvh::ref {

/// The Hit of a ray that hits nothing: t = +inf, u = v = 0, prim = kMiss.
inline constexpr Hit kNoHit{std::numeric_limits<float>::infinity(), 0.0f, 0.0f, kMiss};

/// True for a ray that misses everything by definition: a NaN in origin, dir, tmin or tmax; an
/// infinite origin or dir component; dir == 0 (any signs of zero); or tmin > tmax. Infinite
/// tmin and tmax are fine (tmax = +inf is the usual "no limit").
bool is_degenerate(const Ray& ray);

/// The per-ray part of the watertight test (Woop, Benthin, Wald 2013, "Watertight Ray/Triangle
/// Intersection", JCGT 2(1), section 3): the axes of the ray-aligned frame and the shear that
/// turns the ray into the +z axis.
struct WatertightRay {
  /// Computes the constants; a degenerate ray (see is_degenerate) gets kx, ky, kz = 0, 1, 2,
  /// zero shear and degenerate = true.
  explicit WatertightRay(const Ray& ray);

  int kx;           // kz + 1 mod 3, or ky's value when dir[kz] < 0
  int ky;           // kx + 1 mod 3, or kx's value when dir[kz] < 0
  int kz;           // the axis of the largest |dir|; on ties the lowest axis
  float sx;         // dir[kx] / dir[kz]
  float sy;         // dir[ky] / dir[kz]
  float sz;         // 1 / dir[kz]
  bool degenerate;  // is_degenerate(ray): every test misses
};

/// The watertight test of the ray against triangle (a, b, c), in float only. On a hit, returns
/// true with t in [ray.tmin, ray.tmax] (both ends included) and u, v the barycentric weights of
/// b and c (Hit's convention); otherwise returns false and leaves t, u, v unchanged.
///
/// An edge function equal to 0 counts as inside, so a ray exactly through an edge shared by two
/// triangles hits both, and rounding can add hits near edges and vertices but never remove one:
/// between triangles that share their vertices no ray slips through (the argument is in
/// oracle.cpp). A zero determinant is a miss. A triangle with two equal vertices is never hit
/// (its edge functions cancel exactly). A triangle seen edge-on, or one with three distinct
/// collinear vertices, usually has a zero determinant, but the shear's rounding can open it
/// into a sliver that a ray through its line hits (about 9% of rays aimed at random points of
/// a collinear triangle). There is no double-precision retry of zero edge functions (the
/// paper's optional step), so the kernels need no fp64. Both windings hit.
///
/// `wray` must be WatertightRay(ray).
bool intersect_triangle(const WatertightRay& wray, const Ray& ray, glm::vec3 a, glm::vec3 b,
                        glm::vec3 c, float& t, float& u, float& v);

/// The closest hit of the ray over all triangles of the mesh, or kNoHit: the smallest t, and
/// among triangles hit at exactly that t the one with the smallest index. Throws Error when
/// validate(mesh) does. Costs one intersect_triangle per triangle.
Hit trace_brute(const Mesh& mesh, const Ray& ray);

/// Whether any triangle is hit with t in [tmin, tmax]; agrees with
/// trace_brute(mesh, ray).prim != kMiss. Throws Error when validate(mesh) does.
bool occluded_brute(const Mesh& mesh, const Ray& ray);

/// trace_brute for each ray, spread over the hardware threads (std::thread). About 14 ns per
/// ray and triangle per core at -O2, 55 ns at -O0 (x86-64): 100k rays on 1280 triangles take
/// 2 s on one core at -O2.
std::vector<Hit> trace_brute(const Mesh& mesh, std::span<const Ray> rays);

/// occluded_brute for each ray (1 = occluded, 0 = not), spread over the hardware threads.
std::vector<std::uint8_t> occluded_brute(const Mesh& mesh, std::span<const Ray> rays);

/// The same hit bit for bit: prim, t, u and v.
bool same_hit(const Hit& a, const Hit& b);

/// The smallest barycentric weight of the ray's crossing of triangle `prim`'s plane, in double
/// precision from the float inputs: >= 0 inside, < 0 outside (relative to the triangle); -inf
/// when the ray is parallel to the plane.
double double_precision_weight(const Mesh& mesh, const Ray& ray, std::uint32_t prim);

/// Whether `got` (a traversal's answer) agrees with `oracle` (trace_brute's): the same hit bit
/// for bit, or, where the oracle's float hit is an artifact (a weight below -1e-2 in double
/// precision: two edge functions cancelled to 0 in float for a triangle far from the ray, which
/// a BVH culls), the oracle's answer without such artifacts. Costs one trace_brute where the
/// hits differ.
bool agrees_with_oracle(const Mesh& mesh, const Ray& ray, const Hit& got, const Hit& oracle);

}  // namespace clbvh::ref
