// Bounds and Morton code kernels against the serial reference, bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <random>

#include "host/bvh_impl.hpp"
#include "host/radix_sort.hpp"
#include "host/stages.hpp"
#include "lib/reference.hpp"
#include "lib/workspace.hpp"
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
                        std::size_t morton_local = 0,
                        detail::MortonShape shape = detail::MortonShape::Auto) {
  auto& ctx = test::test_context().impl();
  DeviceMesh dmesh;
  Buffer partials, bounds, keys, values;
  detail::upload_mesh(ctx, mesh.vertices, mesh.triangles, dmesh);
  detail::compute_bounds(ctx, dmesh, partials, bounds, config);
  DeviceResult r{};
  ctx.read(bounds, &r.bounds, sizeof(SceneBounds), "bounds");
  const std::size_t n = mesh.triangles.size();
  detail::compute_morton(ctx, dmesh, bounds, 30, keys, values, morton_local, shape);
  r.keys30 = ctx.download<std::uint32_t>(keys, n, "keys");
  detail::compute_morton(ctx, dmesh, bounds, 63, keys, values, morton_local, shape);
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

// Both shapes of the code kernels (one triangle per work-item, and 64 per work-item in
// vector lanes, whatever the device type).
void expect_matches_reference(const Mesh& mesh, const detail::BoundsConfig& config = {},
                              std::size_t morton_local = 0) {
  const SceneBounds expected = ref::scene_bounds(mesh);
  const auto codes30 = ref::morton_codes30(mesh, expected);
  const auto codes63 = ref::morton_codes63(mesh, expected);
  for (auto shape : {detail::MortonShape::PerTriangle, detail::MortonShape::Lanes}) {
    SCOPED_TRACE(shape == detail::MortonShape::Lanes ? "lanes" : "one triangle per work-item");
    const DeviceResult r = run_device(mesh, config, morton_local, shape);
    expect_bounds_equal(r.bounds, expected);
    EXPECT_EQ(r.keys30, codes30);
    EXPECT_EQ(r.keys63, codes63);
    ASSERT_EQ(r.values.size(), mesh.triangles.size());
    for (std::size_t i = 0; i < r.values.size(); ++i) ASSERT_EQ(r.values[i], i);
  }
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

TEST(Morton, EveryTailOfTheLanesShape) {
  // Counts around the lanes shape's 8 triangles per vector and 64 per work-item.
  for (std::size_t n : {1u, 2u, 7u, 8u, 9u, 63u, 64u, 65u, 71u, 128u, 130u}) {
    SCOPED_TRACE(std::to_string(n) + " triangles");
    expect_matches_reference(scenes::random_soup(n, 40u + static_cast<unsigned>(n)));
  }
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
  Mesh mesh{{{0, 0, 0}, {0, 0, 0}, {0, 0, 0}, {3, 3, 3}, {3, 3, 3}, {3, 3, 3}},
            {{0, 1, 2}, {3, 4, 5}}};
  const DeviceResult r = run_device(mesh);
  EXPECT_EQ(r.keys30[0], 0u);
  EXPECT_EQ(r.keys30[1], (1u << 30) - 1);
  EXPECT_EQ(r.keys63[1], (1ull << 63) - 1);
}

// Clumps of `per_clump` tiny triangles, each clump inside one cell of the 30-bit grid (the
// centroid box is the unit cube, a cell 1/1024 wide) but spread over many of the 63-bit grid;
// `thin_z` squeezes every z into [0, thin_z] instead.
Mesh clumps(int count, int per_clump, unsigned seed, float thin_z = 0.0f) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  Mesh mesh;
  auto add = [&mesh](glm::vec3 p, float size) {
    const auto base = static_cast<unsigned>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(),
                         {p, p + glm::vec3(size, 0, 0), p + glm::vec3(0, size, 0)});
    mesh.triangles.push_back({base, base + 1, base + 2});
  };
  add({0, 0, 0}, 1e-7f);  // the corners of the centroid box
  add({1, 1, thin_z > 0.0f ? thin_z : 1.0f}, 1e-7f);
  for (int c = 0; c < count; ++c) {
    // A clump centre in the middle of a 30-bit cell, the clump well inside it.
    const glm::vec3 cell(std::floor(unit(rng) * 1000.0f), std::floor(unit(rng) * 1000.0f),
                         std::floor(unit(rng) * 1000.0f));
    const glm::vec3 centre = (cell + 0.5f) / 1024.0f;
    for (int k = 0; k < per_clump; ++k) {
      glm::vec3 p = centre + (glm::vec3(unit(rng), unit(rng), unit(rng)) - 0.5f) * 2e-4f;
      if (thin_z > 0.0f) p.z = centre.z * thin_z;  // still one 30-bit cell per clump
      add(p, 1e-7f);
    }
  }
  return mesh;
}

struct Refined {
  bool ok = false;
  std::vector<std::uint64_t> keys;
  std::vector<std::uint32_t> order;
};

// The 30-bit sort on the device, then refine_morton63.
Refined refine_on_device(const Mesh& mesh, std::size_t local = 0) {
  auto& ctx = test::test_context().impl();
  DeviceMesh dmesh;
  Buffer partials, bounds, keys30, order, keys63, codes, values, status;
  detail::upload_mesh(ctx, mesh.vertices, mesh.triangles, dmesh);
  detail::compute_bounds(ctx, dmesh, partials, bounds);
  detail::compute_morton(ctx, dmesh, bounds, 30, keys30, order);
  const std::size_t n = mesh.triangles.size();
  detail::workspace(ctx).sorter.sort(ctx, keys30, order, n, 32, 30);
  Refined r;
  r.ok = detail::refine_morton63(ctx, dmesh, bounds, keys30, keys63, order, {codes, values, status},
                                 local)
             .ok;
  r.keys = ctx.download<std::uint64_t>(keys63, n, "keys");
  r.order = ctx.download<std::uint32_t>(order, n, "order");
  return r;
}

// The triangles by (63-bit code, index), from the serial reference's codes.
Refined reference_63_order(const Mesh& mesh) {
  const auto codes = ref::morton_codes63(mesh, ref::scene_bounds(mesh));
  Refined r;
  r.ok = true;
  r.order.resize(codes.size());
  std::iota(r.order.begin(), r.order.end(), 0u);
  std::stable_sort(r.order.begin(), r.order.end(),
                   [&](std::uint32_t a, std::uint32_t b) { return codes[a] < codes[b]; });
  for (std::uint32_t t : r.order) r.keys.push_back(codes[t]);
  return r;
}

TEST(Morton, RefiningThe30BitOrderGivesThe63BitSort) {
  // Runs of equal 30-bit codes short (insertion sort), long (heap sort), and mixed.
  for (const auto& [count, per_clump] :
       {std::pair{300, 5}, std::pair{20, 700}, std::pair{60, 33}}) {
    SCOPED_TRACE(std::to_string(count) + " clumps of " + std::to_string(per_clump));
    const Mesh mesh = clumps(count, per_clump, 11u * count + per_clump);
    const Refined expected = reference_63_order(mesh);
    for (std::size_t local : {0u, 1u, 7u}) {
      const Refined got = refine_on_device(mesh, local);
      ASSERT_TRUE(got.ok) << "local " << local;
      EXPECT_EQ(got.keys, expected.keys) << "local " << local;
      EXPECT_EQ(got.order, expected.order) << "local " << local;
    }
  }
}

TEST(Morton, RefiningDeclinesARunTooLongForOneWorkItem) {
  const Mesh mesh = clumps(3, static_cast<int>(detail::kMaxRefineRun) + 1, 5);
  EXPECT_FALSE(refine_on_device(mesh).ok);
  const Mesh fits = clumps(3, static_cast<int>(detail::kMaxRefineRun) - 2, 5);
  const Refined got = refine_on_device(fits);
  ASSERT_TRUE(got.ok);
  EXPECT_EQ(got.order, reference_63_order(fits).order);
}

TEST(Morton, RefiningDeclinesCellsThatDoNotNest) {
  // A centroid box about 1e-34 deep in z: 1024 / depth overflows to the FLT_MAX clamp, where
  // the 63-bit cells are no longer halves of halves of the 30-bit ones.
  const Mesh mesh = clumps(50, 10, 7, 1e-34f);
  const SceneBounds b = ref::scene_bounds(mesh);
  ASSERT_GT(b.centroid_hi[2] - b.centroid_lo[2], 0.0f);
  ASSERT_LT(b.centroid_hi[2] - b.centroid_lo[2], 1e-33f);
  EXPECT_FALSE(refine_on_device(mesh).ok);
}

// Auto Morton bits widens to 63 bits above wide_codes_threshold of repeated 30-bit codes, and
// only there; duplicate_threshold decides the builder alone. A value outside [0, 1] is an Error.
TEST(Morton, WideCodesThresholdDecidesTheWidth) {
  const Mesh mesh = clumps(300, 5, 1);  // 1200 of 1502 codes repeat (80%)
  auto& ctx = test::test_context();
  BuildOptions options;
  options.builder = Builder::Apetrei;
  const Bvh narrow = build(ctx, mesh, options);
  const double fraction = static_cast<double>(narrow.stats().duplicate_codes) /
                          static_cast<double>(mesh.triangles.size());
  ASSERT_GT(fraction, 0.5);
  ASSERT_LT(fraction, options.wide_codes_threshold);
  EXPECT_EQ(narrow.stats().morton_bits, 30u);
  options.wide_codes_threshold = 0.5;
  EXPECT_EQ(build(ctx, mesh, options).stats().morton_bits, 63u);
  options.builder = Builder::Auto;
  options.wide_codes_threshold = 0.9;
  const Bvh automatic = build(ctx, mesh, options);
  EXPECT_EQ(automatic.stats().builder, Builder::Hlbvh) << "above duplicate_threshold";
  EXPECT_EQ(automatic.stats().morton_bits, 30u);
  for (const double bad : {-0.1, 1.5, std::nan("")}) {
    options.wide_codes_threshold = bad;
    EXPECT_THROW(build(ctx, mesh, options), Error) << bad;
  }
}

TEST(Morton, AutoWidthBuildsTheTreeOfForced63BitCodes) {
  // build() widens crowded scenes' codes by refining the 30-bit order, or where it declines
  // (long runs, cells that do not nest) by sorting again: the same keys, order and tree.
  const Mesh meshes[] = {clumps(300, 5, 1),
                         clumps(3, static_cast<int>(detail::kMaxRefineRun) + 1, 2),
                         clumps(50, 10, 3, 1e-34f), scenes::dense_object_in_room(4, 1000.0f)};
  auto& ctx = test::test_context();
  for (const Mesh& mesh : meshes) {
    SCOPED_TRACE(std::to_string(mesh.triangles.size()) + " triangles");
    BuildOptions options = test::binary();  // a wide tree keeps no Morton codes to compare
    options.builder = Builder::Apetrei;
    options.wide_codes_threshold = 0.01;  // the widening itself is tested, on every mesh
    const Bvh widened = build(ctx, mesh, options);
    ASSERT_EQ(widened.stats().morton_bits, 63u) << widened.stats().duplicate_codes << " duplicates";
    options.morton_bits = MortonBits::Bits63;
    const Bvh forced = build(ctx, mesh, options);
    const auto& a = widened.impl();
    const auto& b = forced.impl();
    const std::size_t n = mesh.triangles.size();
    EXPECT_EQ(ctx.impl().download<std::uint64_t>(a.binary()->keys, n, "keys"),
              ctx.impl().download<std::uint64_t>(b.binary()->keys, n, "keys"));
    EXPECT_EQ(ctx.impl().download<std::uint32_t>(a.order, n, "order"),
              ctx.impl().download<std::uint32_t>(b.order, n, "order"));
    EXPECT_EQ(widened.stats().sah_cost, forced.stats().sah_cost);
    EXPECT_EQ(widened.stats().bytes, forced.stats().bytes);
  }
}

}  // namespace
}  // namespace clbvh
