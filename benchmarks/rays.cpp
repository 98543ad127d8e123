#include "benchmarks/rays.hpp"

#include <algorithm>
#include <cmath>
#include <glm/glm.hpp>
#include <limits>

#include "lib/random.hpp"

namespace clbvh::bench {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

glm::vec3 hit_point(const Ray& ray, const Hit& hit) { return ray.origin + hit.t * ray.dir; }

}  // namespace

Aabb bounds_of(const Mesh& mesh) {
  Aabb box;
  for (const auto& v : mesh.vertices) {
    box.lower = glm::min(box.lower, v);
    box.upper = glm::max(box.upper, v);
  }
  return box;
}

Camera framing_camera(const Mesh& mesh) {
  const Aabb box = bounds_of(mesh);
  Camera cam;
  if (box.empty()) return cam;
  const glm::vec3 center = 0.5f * (box.lower + box.upper);
  const float radius = 0.5f * glm::length(box.upper - box.lower);
  const glm::vec3 dir = glm::normalize(glm::vec3(0.55f, 0.35f, 1.0f));
  cam.target = center;
  cam.eye = center + dir * (radius / std::sin(glm::radians(0.5f * cam.fov_y_degrees)));
  return cam;
}

Camera interior_camera(const Mesh& mesh) {
  const Aabb box = bounds_of(mesh);
  Camera cam;
  if (box.empty()) return cam;
  const glm::vec3 extent = box.upper - box.lower;
  const glm::vec3 center = 0.5f * (box.lower + box.upper);
  cam.fov_y_degrees = 65.0f;
  cam.eye = center - glm::vec3(0.0f, 0.2f * extent.y, 0.0f);
  const glm::vec3 along = extent.x >= extent.z ? glm::vec3(1, 0, 0) : glm::vec3(0, 0, 1);
  cam.target = cam.eye + along * 0.5f * std::max(extent.x, extent.z) +
               glm::vec3(0.0f, 0.05f * extent.y, 0.0f);
  return cam;
}

Camera demo_camera() {
  Camera cam;
  cam.eye = {0.0f, 0.25f, 0.97f};
  cam.target = {0.0f, -0.65f, -0.15f};
  cam.fov_y_degrees = 72.0f;
  return cam;
}

std::vector<Ray> camera_rays(const Camera& camera, int width, int height) {
  std::vector<Ray> rays;
  rays.reserve(static_cast<std::size_t>(width) * static_cast<std::size_t>(height));
  const glm::vec3 forward = glm::normalize(camera.target - camera.eye);
  const glm::vec3 right = glm::normalize(glm::cross(forward, camera.up));
  const glm::vec3 up = glm::cross(right, forward);
  const float half_h = std::tan(glm::radians(0.5f * camera.fov_y_degrees));
  const float half_w = half_h * static_cast<float>(width) / static_cast<float>(height);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const float sx = (2.0f * (static_cast<float>(x) + 0.5f) / static_cast<float>(width) - 1.0f);
      const float sy = (1.0f - 2.0f * (static_cast<float>(y) + 0.5f) / static_cast<float>(height));
      const glm::vec3 dir = glm::normalize(forward + sx * half_w * right + sy * half_h * up);
      rays.push_back({camera.eye, 0.0f, dir, kInf});
    }
  }
  return rays;
}

glm::vec3 facing_normal(const Mesh& mesh, std::uint32_t prim, glm::vec3 dir) {
  const auto& t = mesh.triangles[prim];
  const glm::vec3 a = mesh.vertices[t.x], b = mesh.vertices[t.y], c = mesh.vertices[t.z];
  glm::vec3 n = glm::cross(b - a, c - a);
  const float len = glm::length(n);
  n = len > 0.0f ? n / len : -dir;
  return glm::dot(n, dir) > 0.0f ? -n : n;
}

SpawnedRays shadow_rays(const Mesh& mesh, std::span<const Ray> primary, std::span<const Hit> hits,
                        glm::vec3 light, float epsilon) {
  SpawnedRays out;
  for (std::size_t i = 0; i < hits.size(); ++i) {
    if (hits[i].prim == kMiss) continue;
    const glm::vec3 n = facing_normal(mesh, hits[i].prim, primary[i].dir);
    const glm::vec3 p = hit_point(primary[i], hits[i]) + epsilon * n;
    out.rays.push_back({p, 0.0f, light - p, 1.0f - 1e-4f});
    out.source.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

SpawnedRays diffuse_rays(const Mesh& mesh, std::span<const Ray> primary, std::span<const Hit> hits,
                         float max_distance, float epsilon, std::uint32_t seed) {
  detail::Pcg32 rng(seed);
  SpawnedRays out;
  for (std::size_t i = 0; i < hits.size(); ++i) {
    const float u1 = rng.next_float(), u2 = rng.next_float();
    if (hits[i].prim == kMiss) continue;
    const glm::vec3 n = facing_normal(mesh, hits[i].prim, primary[i].dir);
    // Cosine-weighted direction in the frame of n.
    const glm::vec3 helper = std::abs(n.x) > 0.5f ? glm::vec3(0, 1, 0) : glm::vec3(1, 0, 0);
    const glm::vec3 t = glm::normalize(glm::cross(helper, n));
    const glm::vec3 b = glm::cross(n, t);
    const float r = std::sqrt(u1), phi = 6.2831853f * u2;
    const glm::vec3 dir =
        r * std::cos(phi) * t + r * std::sin(phi) * b + std::sqrt(std::max(0.0f, 1.0f - u1)) * n;
    out.rays.push_back({hit_point(primary[i], hits[i]) + epsilon * n, 0.0f, dir, max_distance});
    out.source.push_back(static_cast<std::uint32_t>(i));
  }
  return out;
}

}  // namespace clbvh::bench
