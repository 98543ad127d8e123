// The CPU ground truth of the trace kernels.
//
// Every floating-point operation of the ray/triangle test is its own statement, in float, and
// contraction into FMA is off for this file (the pragma below; -ffp-contract=off on the command
// line says the same). A fused a*b - c*d rounds once instead of twice, which breaks the exact
// negation of a shared edge's function in its two triangles, and with it watertightness
// (Woop, Benthin & Wald 2013, "Watertight Ray/Triangle Intersection").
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

// Per ray (WatertightRay), with d = ray.dir:
//   kz = 0; if (|d[1]| > |d[kz]|) kz = 1; if (|d[2]| > |d[kz]|) kz = 2   (ties: lowest axis)
//   kx = kz + 1 mod 3; ky = kx + 1 mod 3; if (d[kz] < 0) swap(kx, ky)    (keeps the winding)
//   sx = d[kx] / d[kz];  sy = d[ky] / d[kz];  sz = 1.0f / d[kz]
WatertightRay::WatertightRay(const Ray& ray)
    : kx(0), ky(1), kz(2), sx(0.0f), sy(0.0f), sz(0.0f), degenerate(is_degenerate(ray)) {
  if (degenerate) return;
  const glm::vec3 d = ray.dir;
  kz = 0;
  if (std::fabs(d[1]) > std::fabs(d[kz])) kz = 1;
  if (std::fabs(d[2]) > std::fabs(d[kz])) kz = 2;
  kx = kz == 2 ? 0 : kz + 1;
  ky = kx == 2 ? 0 : kx + 1;
  if (d[kz] < 0.0f) std::swap(kx, ky);
  sx = d[kx] / d[kz];
  sy = d[ky] / d[kz];
  sz = 1.0f / d[kz];
}

namespace {

// Per triangle, in this order, each line one rounding (o = ray.origin; the same for b and c):
//   1. translate:  ax = a[kx] - o[kx];  ay = a[ky] - o[ky];  az = a[kz] - o[kz]
//   2. shear:      p = sx * az;  ax = ax - p;   q = sy * az;  ay = ay - q
//   3. edge functions, each two products then a difference:
//        U = (cx * by) - (cy * bx)     edge b->c, the weight of a
//        V = (ax * cy) - (ay * cx)     edge c->a, the weight of b
//        W = (bx * ay) - (by * ax)     edge a->b, the weight of c
//   3b. if U, V or W == 0: recompute all three as difference_of_products (Kahan, fma), whose
//       signs are exact; a plain difference has the exact sign or is 0 (rounding is monotonic)
//   4. miss if (U < 0 || V < 0 || W < 0) && (U > 0 || V > 0 || W > 0)
//   5. det = (U + V) + W;  miss if det == 0
//   6. az = sz * az;  bz = sz * bz;  cz = sz * cz
//      T = ((U * az) + (V * bz)) + (W * cz)
//   7. t = T / det;  miss unless tmin <= t && t <= tmax   (a NaN t misses)
//   8. u = V / det;  v = W / det   (a zero t, u or v is +0)
//
// Why there are no holes: each edge function has the form E(P, Q) = (Qx * Py) - (Qy * Px) for
// the directed edge P->Q. The neighbour across the edge computes E(Q, P) from the same sheared
// vertices, and with commuted products and a negated difference that is exactly -E(P, Q). And
// since rounding is monotonic, a computed E has the sign of the exact one (for the sheared
// vertices) or is 0. So a triangle whose sheared projection contains the ray's point exactly
// is never rejected in step 4; zeros count as inside, which can add hits on edges and vertices
// but never remove one. It can fail only where a triangle's projected area underflows to
// det == 0 or where intermediate values overflow (T grows with the cube of the distance from
// the origin: beyond about 1e12 for a unit direction).
//
// The kernels must also divide with correct rounding (-cl-fp32-correctly-rounded-divide-sqrt;
// OpenCL allows 2.5 ulp otherwise), keep denormals, and never use native_ or mad variants, for
// t, u and v to match bit for bit.

/// a * b - c * d with the sign of the exact value (0 only when it is exactly 0): Kahan's
/// algorithm, within 2 ulps of the exact result (Jeannerod, Louvet, Muller 2013). The fma calls
/// are explicit, so they are fused whatever the contraction setting.
float difference_of_products(float a, float b, float c, float d) {
  const float w = c * d;
  const float e = std::fma(-c, d, w);  // exactly w - c * d
  const float f = std::fma(a, b, -w);
  return f + e;
}

/// intersect_triangle on plain arrays: o is the ray origin, a, b, c the corners (x, y, z).
bool intersect_corners(const WatertightRay& wray, const float* o, float tmin, float tmax,
                       const float* a, const float* b, const float* c, float& t, float& u,
                       float& v) {
  if (wray.degenerate) return false;
  const int kx = wray.kx;
  const int ky = wray.ky;
  const int kz = wray.kz;
  // 1. Translate to the ray origin.
  float ax = a[kx] - o[kx];
  float ay = a[ky] - o[ky];
  const float az = a[kz] - o[kz];
  float bx = b[kx] - o[kx];
  float by = b[ky] - o[ky];
  const float bz = b[kz] - o[kz];
  float cx = c[kx] - o[kx];
  float cy = c[ky] - o[ky];
  const float cz = c[kz] - o[kz];

  // 2. Shear so the ray runs along +z.
  const float sx_az = wray.sx * az;
  ax = ax - sx_az;
  const float sy_az = wray.sy * az;
  ay = ay - sy_az;
  const float sx_bz = wray.sx * bz;
  bx = bx - sx_bz;
  const float sy_bz = wray.sy * bz;
  by = by - sy_bz;
  const float sx_cz = wray.sx * cz;
  cx = cx - sx_cz;
  const float sy_cz = wray.sy * cz;
  cy = cy - sy_cz;

  // 3. Scaled barycentrics: 2D edge functions of the origin.
  const float cx_by = cx * by;
  const float cy_bx = cy * bx;
  float edge_u = cx_by - cy_bx;
  const float ax_cy = ax * cy;
  const float ay_cx = ay * cx;
  float edge_v = ax_cy - ay_cx;
  const float bx_ay = bx * ay;
  const float by_ax = by * ax;
  float edge_w = bx_ay - by_ax;
  // 3b. A zero may be a nonzero value lost to rounding (two nearly equal products, e.g. a small
  // triangle far from the ray): then all three are recomputed with exact signs (the paper
  // retries in double; Kahan's difference of products does it in float).
  if (edge_u == 0.0f || edge_v == 0.0f || edge_w == 0.0f) {
    edge_u = difference_of_products(cx, by, cy, bx);
    edge_v = difference_of_products(ax, cy, ay, cx);
    edge_w = difference_of_products(bx, ay, by, ax);
  }

  // 4. Outside when the signs differ; a zero takes either side.
  const bool any_negative = edge_u < 0.0f || edge_v < 0.0f || edge_w < 0.0f;
  const bool any_positive = edge_u > 0.0f || edge_v > 0.0f || edge_w > 0.0f;
  if (any_negative && any_positive) return false;

  // 5. The determinant; zero means the triangle is seen edge-on or is degenerate.
  const float uv = edge_u + edge_v;
  const float det = uv + edge_w;
  if (det == 0.0f) return false;

  // 6. Scaled distance.
  const float sz_az = wray.sz * az;
  const float sz_bz = wray.sz * bz;
  const float sz_cz = wray.sz * cz;
  const float ua = edge_u * sz_az;
  const float vb = edge_v * sz_bz;
  const float wc = edge_w * sz_cz;
  const float uavb = ua + vb;
  const float scaled_t = uavb + wc;

  // 7. Distance, range checked with both ends included.
  const float hit_t = scaled_t / det;
  if (!(tmin <= hit_t && hit_t <= tmax)) return false;

  // 8. Barycentric weights of b and c.
  // (a zero is +0: the kernels cannot rely on their compilers to keep signed zeros)
  auto plus_zero = [](float x) { return x == 0.0f ? 0.0f : x; };
  t = plus_zero(hit_t);
  u = plus_zero(edge_v / det);
  v = plus_zero(edge_w / det);
  return true;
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
