#include "tests/support/traversal_cases.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <iterator>
#include <map>
#include <stdexcept>
#include <tuple>
#include <utility>

#include "lib/oracle.hpp"
#include "tests/support/rays.hpp"

namespace clbvh::test {

std::vector<Ray> ray_mix(const Mesh& mesh, glm::vec3 eye, std::uint32_t seed,
                         const RayMixSizes& sizes) {
  const Aabb box = bounds_of(mesh);
  RayMaker rm(seed);
  std::vector<Ray> rays;
  add_camera_rays(rays, eye, 0.5f * (box.lower + box.upper), sizes.camera, sizes.camera, 0.8f);
  add_random_rays(rays, rm, box, sizes.random);
  add_aimed_rays(rays, rm, mesh, box, sizes.aimed);
  add_axis_rays(rays, rm, box, sizes.axis);
  add_edge_rays(rays, rm, mesh, sizes.edge_triangles);
  return rays;
}

const TraversalCase& traversal_case(const std::string& name, std::uint32_t seed,
                                    const RayMixSizes& sizes) {
  using Key = std::tuple<std::string, std::uint32_t, int, std::size_t, std::size_t, std::size_t,
                         std::size_t>;
  static std::map<Key, TraversalCase> cases;
  const Key key{name,        seed,       sizes.camera,        sizes.random,
                sizes.aimed, sizes.axis, sizes.edge_triangles};
  if (auto it = cases.find(key); it != cases.end()) return it->second;
  const auto* const at = std::find(std::begin(kTraversalScenes), std::end(kTraversalScenes), name);
  if (at == std::end(kTraversalScenes)) {
    throw std::invalid_argument("traversal_case: no scene named " + name);
  }
  const auto index = static_cast<std::uint32_t>(at - std::begin(kTraversalScenes));
  TraversalCase c;
  glm::vec3 eye;
  switch (index) {
    case 0:
      c.mesh = scenes::icosphere(4);
      eye = {0.5f, 1.0f, 3.0f};
      break;
    case 1:
      c.mesh = scenes::random_soup(4000, 9);
      eye = {0.5f, 0.7f, -1.5f};
      break;
    case 2:
      c.mesh = scenes::closed_room(12);
      eye = {0.3f, 0.2f, 0.6f};
      break;
    case 3:
      c.mesh = scenes::dense_object_in_room(3);
      eye = {0.0f, 0.005f, 0.05f};
      break;
    default:
      c.mesh = scenes::demo();
      eye = {0.0f, 0.1f, 0.9f};
      break;
  }
  c.rays = ray_mix(c.mesh, eye, seed + index, sizes);
  c.expected = ref::trace_brute(c.mesh, c.rays);
  return cases.emplace(key, std::move(c)).first->second;
}

void expect_stackless_matches_stack(Context& ctx, const Bvh& bvh, const Mesh& mesh,
                                    std::span<const Ray> rays, const std::vector<Hit>& expected,
                                    const std::string& what) {
  TraceOptions stack_options;
  stack_options.traversal = Traversal::Stack;
  TraceOptions bk_options;
  bk_options.traversal = Traversal::Stackless;
  const std::vector<Hit> stack = trace(ctx, bvh, rays, stack_options);
  const std::vector<Hit> bk = trace(ctx, bvh, rays, bk_options);
  const std::vector<std::uint8_t> stack_any = occluded(ctx, bvh, rays, stack_options);
  const std::vector<std::uint8_t> bk_any = occluded(ctx, bvh, rays, bk_options);
  ASSERT_EQ(stack.size(), rays.size()) << what;
  ASSERT_EQ(bk.size(), rays.size()) << what;
  ASSERT_EQ(stack_any.size(), rays.size()) << what;
  ASSERT_EQ(bk_any.size(), rays.size()) << what;
  ASSERT_EQ(expected.size(), rays.size()) << what;
  std::size_t differ = 0, wrong = 0, any_differ = 0, any_wrong = 0;
  for (std::size_t i = 0; i < rays.size(); ++i) {
    if (!same_hit(bk[i], stack[i]) && ++differ <= 3) {
      ADD_FAILURE() << what << ": ray " << i << " " << describe(rays[i]) << "\n  stackless "
                    << describe(bk[i]) << "\n  stack     " << describe(stack[i]);
    }
    if (!agrees_with_oracle(mesh, rays[i], stack[i], expected[i]) && ++wrong <= 3) {
      ADD_FAILURE() << what << ": ray " << i << " " << describe(rays[i]) << "\n  stack  "
                    << describe(stack[i]) << "\n  oracle " << describe(expected[i]);
    }
    if (bk_any[i] != stack_any[i] && ++any_differ <= 3) {
      ADD_FAILURE() << what << ": ray " << i << " occluded: stackless " << int{bk_any[i]}
                    << ", stack " << int{stack_any[i]};
    }
    if (stack_any[i] != (stack[i].prim != kMiss ? 1 : 0) && ++any_wrong <= 3) {
      ADD_FAILURE() << what << ": ray " << i << " occluded " << int{stack_any[i]}
                    << " but the closest hit is " << describe(stack[i]);
    }
  }
  EXPECT_EQ(differ, 0u) << what << ": stackless closest hits that differ from the stack kernel's";
  EXPECT_EQ(wrong, 0u) << what << ": closest hits that differ from the oracle's";
  EXPECT_EQ(any_differ, 0u) << what << ": any-hit answers that differ between the traversals";
  EXPECT_EQ(any_wrong, 0u) << what << ": any-hit answers that contradict the closest hit";
}

}  // namespace clbvh::test
