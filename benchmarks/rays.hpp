// Ray sets shared by the render job and the benchmarks: camera rays, and the secondary rays
// (shadow, diffuse) spawned from their hits. Deterministic by seed.
#pragma once

#include <cstdint>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::bench {

/// A pinhole camera.
struct Camera {
  glm::vec3 eye{0.0f};
  glm::vec3 target{0.0f, 0.0f, -1.0f};
  glm::vec3 up{0.0f, 1.0f, 0.0f};
  float fov_y_degrees = 50.0f;
};

/// The box of a mesh's vertices.
Aabb bounds_of(const Mesh& mesh);

/// A camera outside the mesh's box that frames all of it, looking from the front-right-above.
Camera framing_camera(const Mesh& mesh);

/// A camera inside the box (for interiors such as rooms, sponza, sibenik): at the centre,
/// slightly raised, looking along the longest horizontal axis.
Camera interior_camera(const Mesh& mesh);

/// The view of the embedded demo scene (scenes::demo()): from near the front wall, looking
/// down at the objects on the floor.
Camera demo_camera();

/// One ray per pixel through the pixel centre, row-major from the top-left, tmax = inf.
std::vector<Ray> camera_rays(const Camera& camera, int width, int height);

/// The geometric normal of triangle `prim`, facing against `dir`.
glm::vec3 facing_normal(const Mesh& mesh, std::uint32_t prim, glm::vec3 dir);

/// Secondary rays spawned from the hits of a set of primary rays: one per primary hit, none for
/// a miss, in the order of the primary rays, each with the index of the primary ray it comes
/// from (its pixel, for camera rays), so that a set holds real rays only.
struct SpawnedRays {
  std::vector<Ray> rays;
  std::vector<std::uint32_t> source;  // source[i]: the index in `primary` of rays[i]'s hit
};

/// For every hit, a ray from the hit point toward `light` (tmax just short of the light), for
/// an any-hit query. Origins are offset along the normal by a scene-relative epsilon.
SpawnedRays shadow_rays(const Mesh& mesh, std::span<const Ray> primary, std::span<const Hit> hits,
                        glm::vec3 light, float epsilon);

/// For every hit, one cosine-distributed ray into the hemisphere of the facing normal, up to
/// `max_distance` (incoherent "diffuse" rays; ambient occlusion when max_distance is short).
/// The random numbers are drawn per primary ray, hit or not, so each ray's direction depends on
/// `seed` and its primary ray's index only.
SpawnedRays diffuse_rays(const Mesh& mesh, std::span<const Ray> primary, std::span<const Hit> hits,
                         float max_distance, float epsilon, std::uint32_t seed);

}  // namespace clbvh::bench
