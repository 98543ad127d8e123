// The CPU ground truth of the trace kernels. The ray frame and the triangle test are the
// kernels' own (kernels/math/watertight.h, compiled here as C++), so the two agree bit for bit
// by construction: every operation rounds once, in float, and contraction into FMA is off
// for this file (the pragma below; -ffp-contract=off on the command line says the same). A
// fused a*b - c*d rounds once instead of twice, which breaks the exact negation of a shared
// edge's function in its two triangles, and with it watertightness (Woop, Benthin, Wald 2013,
// section 3).
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#include "lib/oracle.hpp"

#include <algorithm>
#include <bit>
#include <cfloat>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <glm/geometric.hpp>
#include <limits>
#include <thread>
#include <utility>
#include <vector>

#include "kernels/math/watertight.h"

namespace clbvh::ref {

// x87 arithmetic would round intermediate results to 80 bits; the kernels round each to float.
static_assert(FLT_EVAL_METHOD == 0, "the oracle needs float arithmetic evaluated in float");

namespace {

bool is_finite(glm::vec3 p) {
  return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
}

}  // namespace

bool is_degenerate(const Ray& ray) {
  if (!is_finite(ray.origin) || !is_finite(ray.dir)) return true;  // NaN or infinite
  if (std::isnan(ray.tmin) || std::isnan(ray.tmax)) return true;
  if (ray.dir.x == 0.0f && ray.dir.y == 0.0f && ray.dir.z == 0.0f) return true;  // +0 and -0
  return ray.tmin > ray.tmax;
}

// The frame of math::watertight_frame, the kernels' make_trace_ray.
WatertightRay::WatertightRay(const Ray& ray)
    : kx(0), ky(1), kz(2), sx(0.0f), sy(0.0f), sz(0.0f), degenerate(is_degenerate(ray)) {
  if (degenerate) return;
  math::watertight_frame(ray.dir.x, ray.dir.y, ray.dir.z, &kx, &ky, &kz, &sx, &sy, &sz);
}

namespace {

/// intersect_triangle on plain arrays: o is the ray origin, a, b, c the corners (x, y, z).
/// Step 1 of the test, translating to the origin and permuting into the ray's frame, then
/// math::watertight_hit, the kernels' steps 2 to 8.
bool intersect_corners(const WatertightRay& wray, const float* o, float tmin, float tmax,
                       const float* a, const float* b, const float* c, float& t, float& u,
                       float& v) {
  if (wray.degenerate) return false;
  const int kx = wray.kx;
  const int ky = wray.ky;
  const int kz = wray.kz;
  return math::watertight_hit(wray.sx, wray.sy, wray.sz, a[kx] - o[kx], a[ky] - o[ky],
                              a[kz] - o[kz], b[kx] - o[kx], b[ky] - o[ky], b[kz] - o[kz],
                              c[kx] - o[kx], c[ky] - o[ky], c[kz] - o[kz], tmin, tmax, 1, &t, &u,
                              &v) != 0;
}

}  // namespace

bool intersect_triangle(const WatertightRay& wray, const Ray& ray, glm::vec3 a, glm::vec3 b,
                        glm::vec3 c, float& t, float& u, float& v) {
  const float o[3] = {ray.origin.x, ray.origin.y, ray.origin.z};
  const float pa[3] = {a.x, a.y, a.z};
  const float pb[3] = {b.x, b.y, b.z};
  const float pc[3] = {c.x, c.y, c.z};
  return intersect_corners(wray, o, ray.tmin, ray.tmax, pa, pb, pc, t, u, v);
}

namespace {

/// The corners of every triangle, 9 floats each (a, b, c as x, y, z), so the loops below read
/// memory in order.
std::vector<float> corners_of(const Mesh& mesh) {
  std::vector<float> corners;
  corners.reserve(9 * mesh.triangles.size());
  for (const glm::uvec3& tri : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const glm::vec3 p = mesh.vertices[tri[k]];
      corners.insert(corners.end(), {p.x, p.y, p.z});
    }
  }
  return corners;
}

/// The closest hit over triangles given by corners_of.
Hit closest_hit(const std::vector<float>& corners, const Ray& ray) {
  const WatertightRay wray(ray);
  Hit best = kNoHit;
  if (wray.degenerate) return best;
  const float o[3] = {ray.origin.x, ray.origin.y, ray.origin.z};
  const std::size_t count = corners.size() / 9;
  const float* tri = corners.data();
  for (std::size_t i = 0; i < count; ++i, tri += 9) {
    float t = 0.0f;
    float u = 0.0f;
    float v = 0.0f;
    if (!intersect_corners(wray, o, ray.tmin, ray.tmax, tri, tri + 3, tri + 6, t, u, v)) {
      continue;
    }
    // Strictly smaller: at equal t the earlier (smaller) triangle index stays.
    if (best.prim == kMiss || t < best.t) best = Hit{t, u, v, static_cast<std::uint32_t>(i)};
  }
  return best;
}

/// Any hit over triangles given by corners_of.
bool any_hit(const std::vector<float>& corners, const Ray& ray) {
  const WatertightRay wray(ray);
  if (wray.degenerate) return false;
  const float o[3] = {ray.origin.x, ray.origin.y, ray.origin.z};
  const float* end = corners.data() + corners.size();
  for (const float* tri = corners.data(); tri != end; tri += 9) {
    float t = 0.0f;
    float u = 0.0f;
    float v = 0.0f;
    if (intersect_corners(wray, o, ray.tmin, ray.tmax, tri, tri + 3, tri + 6, t, u, v)) {
      return true;
    }
  }
  return false;
}

/// Runs body(i) for i in [0, count) on up to hardware_concurrency threads, in contiguous
/// blocks (every ray costs the same, one test per triangle). Small jobs stay on this thread.
template <typename Body>
void parallel_for(std::size_t count, std::size_t cost_per_item, const Body& body) {
  constexpr std::size_t kMinWorkPerThread = std::size_t{1} << 16;
  const std::size_t work = count * std::max<std::size_t>(cost_per_item, 1);
  std::size_t threads = std::max(1u, std::thread::hardware_concurrency());
  threads = std::min({threads, count, std::max<std::size_t>(work / kMinWorkPerThread, 1)});
  if (threads <= 1) {
    for (std::size_t i = 0; i < count; ++i) body(i);
    return;
  }
  std::vector<std::jthread> pool;
  pool.reserve(threads);
  for (std::size_t k = 0; k < threads; ++k) {
    const std::size_t begin = count * k / threads;
    const std::size_t end = count * (k + 1) / threads;
    pool.emplace_back([begin, end, &body] {
      for (std::size_t i = begin; i < end; ++i) body(i);
    });
  }
}

}  // namespace

Hit trace_brute(const Mesh& mesh, const Ray& ray) {
  validate(mesh, "trace_brute");
  return closest_hit(corners_of(mesh), ray);
}

bool occluded_brute(const Mesh& mesh, const Ray& ray) {
  validate(mesh, "occluded_brute");
  return any_hit(corners_of(mesh), ray);
}

std::vector<Hit> trace_brute(const Mesh& mesh, std::span<const Ray> rays) {
  validate(mesh, "trace_brute");
  const std::vector<float> corners = corners_of(mesh);
  std::vector<Hit> hits(rays.size());
  parallel_for(rays.size(), mesh.triangles.size(),
               [&](std::size_t i) { hits[i] = closest_hit(corners, rays[i]); });
  return hits;
}

std::vector<std::uint8_t> occluded_brute(const Mesh& mesh, std::span<const Ray> rays) {
  validate(mesh, "occluded_brute");
  const std::vector<float> corners = corners_of(mesh);
  std::vector<std::uint8_t> occluded(rays.size());
  parallel_for(rays.size(), mesh.triangles.size(),
               [&](std::size_t i) { occluded[i] = any_hit(corners, rays[i]) ? 1 : 0; });
  return occluded;
}

bool same_hit(const Hit& a, const Hit& b) {
  return a.prim == b.prim &&
         std::bit_cast<std::uint32_t>(a.t) == std::bit_cast<std::uint32_t>(b.t) &&
         std::bit_cast<std::uint32_t>(a.u) == std::bit_cast<std::uint32_t>(b.u) &&
         std::bit_cast<std::uint32_t>(a.v) == std::bit_cast<std::uint32_t>(b.v);
}

double double_precision_weight(const Mesh& mesh, const Ray& ray, std::uint32_t prim) {
  const glm::uvec3 t = mesh.triangles[prim];
  const glm::dvec3 o(ray.origin), d(ray.dir);
  const glm::dvec3 a = glm::dvec3(mesh.vertices[t.x]) - o;
  const glm::dvec3 b = glm::dvec3(mesh.vertices[t.y]) - o;
  const glm::dvec3 c = glm::dvec3(mesh.vertices[t.z]) - o;
  const double wa = glm::dot(d, glm::cross(b, c));
  const double wb = glm::dot(d, glm::cross(c, a));
  const double wc = glm::dot(d, glm::cross(a, b));
  const double sum = wa + wb + wc;
  if (sum == 0.0) return -std::numeric_limits<double>::infinity();
  return std::min({wa / sum, wb / sum, wc / sum});
}

namespace {

constexpr double kArtifactWeight = -1e-2;

bool oracle_artifact(const Mesh& mesh, const Ray& ray, const Hit& hit) {
  return hit.prim != kMiss && double_precision_weight(mesh, ray, hit.prim) < kArtifactWeight;
}

Hit oracle_without_artifacts(const Mesh& mesh, const Ray& ray) {
  const WatertightRay wray(ray);
  Hit best = kNoHit;
  for (std::size_t i = 0; i < mesh.triangles.size(); ++i) {
    const glm::uvec3 t = mesh.triangles[i];
    Hit h{0.0f, 0.0f, 0.0f, static_cast<std::uint32_t>(i)};
    if (!intersect_triangle(wray, ray, mesh.vertices[t.x], mesh.vertices[t.y], mesh.vertices[t.z],
                            h.t, h.u, h.v) ||
        oracle_artifact(mesh, ray, h)) {
      continue;
    }
    if (best.prim == kMiss || h.t < best.t) best = h;
  }
  return best;
}

}  // namespace

bool agrees_with_oracle(const Mesh& mesh, const Ray& ray, const Hit& got, const Hit& oracle) {
  if (same_hit(got, oracle)) return true;
  return oracle_artifact(mesh, ray, oracle) && same_hit(got, oracle_without_artifacts(mesh, ray));
}

}  // namespace clbvh::ref
