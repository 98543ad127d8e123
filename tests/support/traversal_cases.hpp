// The scenes, rays and check that the Stackless.* and Implicit.* tests share: the stackless
// traversal against the stack traversal bit for bit, and the stack traversal against the
// brute-force oracle, on one mix of rays per scene.
#pragma once

#include <cstddef>
#include <cstdint>
#include <glm/vec3.hpp>
#include <span>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::test {

/// How many rays of each kind ray_mix makes (the defaults: 12,196 rays).
struct RayMixSizes {
  int camera = 64;                   // a camera x camera image
  std::size_t random = 3000;         // random origins and directions
  std::size_t aimed = 3000;          // aimed at random points of random triangles
  std::size_t axis = 1200;           // axis-parallel, the other components +0 or -0
  std::size_t edge_triangles = 100;  // rays along all three edges of this many triangles (9 each)
};

/// A pinhole camera from `eye` towards the centre of the scene's box; random rays from the box
/// enlarged by a quarter of its size on each side; rays aimed at random triangle points (tmax
/// inf, 1 = at the target, 0.5); axis-parallel rays from the box enlarged by a tenth; rays
/// along triangle edges (grazing). Deterministic by seed (tests/support/rays.hpp).
std::vector<Ray> ray_mix(const Mesh& mesh, glm::vec3 eye, std::uint32_t seed,
                         const RayMixSizes& sizes = {});

/// A scene of the suite, its rays and the oracle's closest hits.
struct TraversalCase {
  Mesh mesh;
  std::vector<Ray> rays;
  std::vector<Hit> expected;
};

/// The suite: icosphere (5120 triangles, camera outside), random_soup (4000), closed_room
/// (1728, camera inside), teapot_in_stadium (1280 + 12, camera near the small object), demo
/// (31088, camera inside the room).
inline constexpr const char* kTraversalScenes[] = {"icosphere", "random_soup", "closed_room",
                                                   "teapot_in_stadium", "demo"};

/// Scene `name` of kTraversalScenes with ray_mix(seed + its position in the list) and the
/// oracle's hits, made once per process for each name, seed and sizes. Throws
/// std::invalid_argument for another name.
const TraversalCase& traversal_case(const std::string& name, std::uint32_t seed,
                                    const RayMixSizes& sizes = {});

/// On every ray: the stackless closest hit equals the stack kernel's bit for bit, the stack
/// kernel's agrees with `expected` (the oracle's, up to its float artifacts:
/// agrees_with_oracle), the any-hit answers of both are equal, and occluded() agrees with the
/// closest hit. Reports the first three rays of each kind of difference.
void expect_stackless_matches_stack(Context& ctx, const Bvh& bvh, const Mesh& mesh,
                                    std::span<const Ray> rays, const std::vector<Hit>& expected,
                                    const std::string& what);

}  // namespace clbvh::test
