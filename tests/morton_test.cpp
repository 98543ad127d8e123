// Bounds and Morton code kernels against the serial reference, bit for bit.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "host/stages.hpp"
#include "lib/reference.hpp"
#include "tests/support/test_context.hpp"

namespace clbvh {
namespace {

using detail::Buffer;
using detail::DeviceMesh;
using detail::SceneBounds;

struct DeviceResult {
  SceneBounds bounds;
  std::vector<std::uint32_t> keys30;
  std::vector<std::uint64_t> keys63;
  std::vector<std::uint32_t> values;
};

DeviceResult run_device(const Mesh& mesh, const detail::BoundsConfig& config = {},
                        std::size_t morton_local = 0) {
  auto& ctx = test::test_context().impl();
  DeviceMesh dmesh;
  Buffer partials, bounds, keys, values;
  detail::upload_mesh(ctx, mesh, dmesh);
  detail::compute_bounds(ctx, dmesh, partials, bounds, config);
  DeviceResult r{};
  ctx.read(bounds, &r.bounds, sizeof(SceneBounds), "bounds");
  const std::size_t n = mesh.triangles.size();
  detail::compute_morton(ctx, dmesh, bounds, 30, keys, values, morton_local);
  r.keys30 = ctx.download<std::uint32_t>(keys, n, "keys");
  detail::compute_morton(ctx, dmesh, bounds, 63, keys, values, morton_local);
  r.keys63 = ctx.download<std::uint64_t>(keys, n, "keys");
  r.values = ctx.download<std::uint32_t>(values, n, "values");
  return r;
}

void expect_bounds_equal(const SceneBounds& a, const SceneBounds& b) {
  EXPECT_EQ(std::memcmp(&a, &b, sizeof(SceneBounds)), 0)
      << "device scene box (" << a.scene_lo[0] << ", " << a.scene_lo[1] << ", " << a.scene_lo[2]
      << ") - (" << a.scene_hi[0] << ", " << a.scene_hi[1] << ", " << a.scene_hi[2]
      << "), reference (" << b.scene_lo[0] << ", " << b.scene_lo[1] << ", " << b.scene_lo[2]
      << ") - (" << b.scene_hi[0] << ", " << b.scene_hi[1] << ", " << b.scene_hi[2] << ")";
}

void expect_matches_reference(const Mesh& mesh, const detail::BoundsConfig& config = {},
                              std::size_t morton_local = 0) {
  const DeviceResult r = run_device(mesh, config, morton_local);
  const SceneBounds expected = ref::scene_bounds(mesh);
  expect_bounds_equal(r.bounds, expected);
  EXPECT_EQ(r.keys30, ref::morton_codes30(mesh, expected));
  EXPECT_EQ(r.keys63, ref::morton_codes63(mesh, expected));
  for (std::size_t i = 0; i < r.values.size(); ++i) ASSERT_EQ(r.values[i], i);
}

TEST(Morton, ExpandBitsKnownValues) {
  EXPECT_EQ(ref::expand_bits10(0), 0u);
  EXPECT_EQ(ref::expand_bits10(1), 1u);
  EXPECT_EQ(ref::expand_bits10(0b11), 0b1001u);
  EXPECT_EQ(ref::expand_bits10(0x3FF), 0x09249249u);
  EXPECT_EQ(ref::expand_bits21(0x1FFFFF), 0x1249249249249249ull);
  EXPECT_EQ(ref::expand_bits21(1ull << 20), 1ull << 60);
}

TEST(Morton, RandomSoupMatchesReference) {
  expect_matches_reference(scenes::random_soup(10007, 1));
}

TEST(Morton, SeveralWorkGroupShapes) {
  const Mesh mesh = scenes::random_soup(5003, 2);
  for (std::size_t local : {1u, 2u, 7u, 64u, 256u}) {
    for (int chunked : {0, 1}) {
      SCOPED_TRACE("local " + std::to_string(local) + " chunked " + std::to_string(chunked));
      expect_matches_reference(mesh, {local, 3, chunked}, local);
    }
  }
}

TEST(Morton, EmptyMeshGivesEmptyBounds) {
  const DeviceResult r = run_device(Mesh{});
  EXPECT_TRUE(std::isinf(r.bounds.scene_lo[0]) && r.bounds.scene_lo[0] > 0);
  EXPECT_TRUE(std::isinf(r.bounds.centroid_hi[2]) && r.bounds.centroid_hi[2] < 0);
  EXPECT_TRUE(r.keys30.empty());
}

TEST(Morton, SingleTriangleIsCellZero) {
  Mesh mesh{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}};
  const DeviceResult r = run_device(mesh);
  ASSERT_EQ(r.keys30.size(), 1u);
  EXPECT_EQ(r.keys30[0], 0u);
  EXPECT_EQ(r.keys63[0], 0u);
}

TEST(Morton, AllCentroidsEqualDoNotDivideByZero) {
  Mesh mesh;
  for (int i = 0; i < 100; ++i) {
    const auto base = static_cast<unsigned>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{-1, 0, 0}, {1, 0, 0}, {0, 0, 0}});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  const DeviceResult r = run_device(mesh);
  for (auto k : r.keys30) ASSERT_EQ(k, 0u);
  for (auto k : r.keys63) ASSERT_EQ(k, 0u);
}

TEST(Morton, FlatSceneUsesTheOtherAxes) {
  // Every triangle in the plane z = 5: the z axis has zero extent.
  Mesh mesh = scenes::random_soup(1000, 3);
  for (auto& v : mesh.vertices) v.z = 5.0f;
  expect_matches_reference(mesh);
  const auto codes = ref::morton_codes30(mesh, ref::scene_bounds(mesh));
  for (auto c : codes) ASSERT_EQ(c & 0x09249249u, 0u) << "z bits must all be zero";
}

TEST(Morton, HugeAndTinyCoordinates) {
  Mesh huge = scenes::random_soup(2000, 4);
  for (auto& v : huge.vertices) v = v * 1e30f - 5e29f;
  expect_matches_reference(huge);
  Mesh tiny = scenes::random_soup(2000, 5);
  for (auto& v : tiny.vertices) v = v * 1e-30f;
  expect_matches_reference(tiny);
  Mesh far = scenes::random_soup(2000, 6);
  for (auto& v : far.vertices) v = v + glm::vec3(1e5f, -1e5f, 3e5f);
  expect_matches_reference(far);
}

TEST(Morton, ExtremeCornersReachTheLastCell) {
  Mesh mesh{{{0, 0, 0}, {0, 0, 0}, {0, 0, 0}, {3, 3, 3}, {3, 3, 3}, {3, 3, 3}}, {{0, 1, 2}, {3, 4, 5}}};
  const DeviceResult r = run_device(mesh);
  EXPECT_EQ(r.keys30[0], 0u);
  EXPECT_EQ(r.keys30[1], (1u << 30) - 1);
  EXPECT_EQ(r.keys63[1], (1ull << 63) - 1);
}

}  // namespace
}  // namespace clbvh
