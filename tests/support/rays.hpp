// Ray sets and hit comparison shared by the trace, stackless and stability tests and by
// `clbvh bench --stability` (header-only, so the benchmark tool can use it without the test
// sources). Deterministic by seed.
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <glm/vec3.hpp>
#include <limits>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "lib/oracle.hpp"
#include "lib/random.hpp"

namespace clbvh::test {

inline constexpr float kInf = std::numeric_limits<float>::infinity();
inline constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

class RayMaker {
 public:
  explicit RayMaker(std::uint32_t seed) : rng_(seed) {}

  float uniform(float lo, float hi) { return lo + (hi - lo) * rng_.next_float(); }
  glm::vec3 in_box(glm::vec3 lo, glm::vec3 hi) {
    return {uniform(lo.x, hi.x), uniform(lo.y, hi.y), uniform(lo.z, hi.z)};
  }
  // A direction uniform on the sphere (rejection from the cube), not normalised exactly.
  glm::vec3 direction() {
    for (;;) {
      const glm::vec3 d = in_box(glm::vec3(-1.0f), glm::vec3(1.0f));
      const float len2 = d.x * d.x + d.y * d.y + d.z * d.z;
      if (len2 > 1e-4f && len2 <= 1.0f) return d;
    }
  }
  // A random point of triangle `i` (barycentrics uniform).
  glm::vec3 on_triangle(const Mesh& mesh, std::size_t i) {
    const glm::uvec3 t = mesh.triangles[i];
    float u = rng_.next_float();
    float v = rng_.next_float();
    if (u + v > 1.0f) {
      u = 1.0f - u;
      v = 1.0f - v;
    }
    const glm::vec3 a = mesh.vertices[t.x];
    const glm::vec3 b = mesh.vertices[t.y];
    const glm::vec3 c = mesh.vertices[t.z];
    return a + u * (b - a) + v * (c - a);
  }
  std::size_t index(std::size_t n) { return rng_.next_u32() % n; }
  bool coin() { return (rng_.next_u32() & 1u) != 0; }
  std::uint32_t next_u32() { return rng_.next_u32(); }

 private:
  detail::Pcg32 rng_;
};

inline Aabb bounds_of(const Mesh& mesh) {
  Aabb box;
  for (const glm::vec3& v : mesh.vertices) {
    box.lower = glm::min(box.lower, v);
    box.upper = glm::max(box.upper, v);
  }
  return box;
}

// A pinhole camera at `eye` looking at `target`, width x height rays with tmin 0, tmax inf.
inline void add_camera_rays(std::vector<Ray>& rays, glm::vec3 eye, glm::vec3 target, int width,
                            int height, float fov_scale) {
  const glm::vec3 forward = glm::normalize(target - eye);
  const glm::vec3 helper = std::fabs(forward.y) < 0.9f ? glm::vec3(0, 1, 0) : glm::vec3(1, 0, 0);
  const glm::vec3 right = glm::normalize(glm::cross(forward, helper));
  const glm::vec3 up = glm::cross(right, forward);
  const auto w = static_cast<float>(width);
  const auto h = static_cast<float>(height);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const float px = ((static_cast<float>(x) + 0.5f) / w * 2.0f - 1.0f) * fov_scale;
      const float py = ((static_cast<float>(y) + 0.5f) / h * 2.0f - 1.0f) * fov_scale * h / w;
      rays.push_back({eye, 0.0f, forward + px * right + py * up, kInf});
    }
  }
}

// Rays from random points of the box enlarged by a quarter of its size on each side, in
// random directions.
inline void add_random_rays(std::vector<Ray>& rays, RayMaker& rm, const Aabb& box,
                            std::size_t count) {
  const glm::vec3 pad = (box.upper - box.lower) * 0.25f;
  for (std::size_t i = 0; i < count; ++i) {
    rays.push_back({rm.in_box(box.lower - pad, box.upper + pad), 0.0f, rm.direction(), kInf});
  }
}

// Rays from random points of the enlarged box towards random points on random triangles; a
// third with tmax 1 (the target itself is at t ~ 1, the edge case of the inclusive range), a
// third with tmax 0.5.
inline void add_aimed_rays(std::vector<Ray>& rays, RayMaker& rm, const Mesh& mesh, const Aabb& box,
                           std::size_t count) {
  const glm::vec3 pad = (box.upper - box.lower) * 0.25f;
  for (std::size_t i = 0; i < count; ++i) {
    const glm::vec3 origin = rm.in_box(box.lower - pad, box.upper + pad);
    const glm::vec3 target = rm.on_triangle(mesh, rm.index(mesh.triangles.size()));
    const float tmax = i % 3 == 0 ? kInf : (i % 3 == 1 ? 1.0f : 0.5f);
    rays.push_back({origin, 0.0f, target - origin, tmax});
  }
}

// Rays along +-x, +-y, +-z with the other two components +0 or -0, from random origins of the
// box enlarged by `pad_fraction` of its size.
inline void add_axis_rays(std::vector<Ray>& rays, RayMaker& rm, const Aabb& box, std::size_t count,
                          float pad_fraction = 0.1f) {
  const glm::vec3 pad = (box.upper - box.lower) * pad_fraction;
  for (std::size_t i = 0; i < count; ++i) {
    glm::vec3 d(rm.coin() ? 0.0f : -0.0f, rm.coin() ? 0.0f : -0.0f, rm.coin() ? 0.0f : -0.0f);
    const auto axis = static_cast<int>(i % 3);
    d[axis] = (i / 3) % 2 == 0 ? 1.0f : -1.0f;
    rays.push_back({rm.in_box(box.lower - pad, box.upper + pad), 0.0f, d, kInf});
  }
}

// Rays running exactly along the edges of `count` random triangles (all three edges each): from
// a vertex through the edge, the same with tmin -1 and tmax 2, and from outside the edge.
inline void add_edge_rays(std::vector<Ray>& rays, RayMaker& rm, const Mesh& mesh,
                          std::size_t count) {
  for (std::size_t i = 0; i < count; ++i) {
    const glm::uvec3 t = mesh.triangles[rm.index(mesh.triangles.size())];
    const glm::vec3 v[3] = {mesh.vertices[t.x], mesh.vertices[t.y], mesh.vertices[t.z]};
    for (int e = 0; e < 3; ++e) {
      const glm::vec3 a = v[e];
      const glm::vec3 b = v[(e + 1) % 3];
      rays.push_back({a, 0.0f, b - a, kInf});
      rays.push_back({a, -1.0f, b - a, 2.0f});
      rays.push_back({a - (b - a), 0.0f, b - a, kInf});
    }
  }
}

// --- Comparison ------------------------------------------------------------------------------

inline std::string describe(const Ray& r) {
  char text[320];
  std::snprintf(text, sizeof text, "ray{o=(%a, %a, %a) tmin=%a d=(%a, %a, %a) tmax=%a}", r.origin.x,
                r.origin.y, r.origin.z, r.tmin, r.dir.x, r.dir.y, r.dir.z, r.tmax);
  return text;
}

inline std::string describe(const Hit& h) {
  char text[160];
  std::snprintf(text, sizeof text, "hit{prim=%u t=%a u=%a v=%a}", h.prim, h.t, h.u, h.v);
  return text;
}

inline std::uint32_t bits(float f) { return std::bit_cast<std::uint32_t>(f); }

// The oracle's comparisons (lib/oracle.hpp), shared with `clbvh verify`.
using ref::agrees_with_oracle;
using ref::double_precision_weight;
using ref::same_hit;

}  // namespace clbvh::test
