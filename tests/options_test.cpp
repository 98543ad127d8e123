// The deprecated names of the BuildOptions and Bvh::Stats fields that moved into groups
// (CHANGELOG.md): detail::resolve_options maps each old option to its new one, and
// detail::mirror_deprecated each new figure to its old name; a build through the old names
// makes the tree of the new ones. (tests/consumer/old_names.cpp compiles a program on them.)
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "lib/build.hpp"
#include "lib/trace.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/tree_check.hpp"

// This file is the in-tree user of the old names, on purpose. GCC 12 also warns of the members
// a designated initialiser leaves to their defaults, which the cases below do on purpose.
#pragma GCC diagnostic ignored "-Wdeprecated-declarations"
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"

namespace clbvh {
namespace {

using test::test_context;

// The groups of `r` against the values wanted.
void expect_groups(const BuildOptions& r, const BuildOptions::Hlbvh& hlbvh,
                   const BuildOptions::Implicit& implicit, bool hash_at_build) {
  EXPECT_EQ(r.hlbvh.cluster_bits, hlbvh.cluster_bits);
  EXPECT_EQ(r.hlbvh.cluster_bits_max, hlbvh.cluster_bits_max);
  EXPECT_EQ(r.hlbvh.top_bins, hlbvh.top_bins);
  EXPECT_EQ(r.hlbvh.cluster_sah, hlbvh.cluster_sah);
  EXPECT_EQ(r.implicit.leaf_size, implicit.leaf_size);
  EXPECT_EQ(r.implicit.quantize, implicit.quantize);
  EXPECT_EQ(r.stackless.hash_at_build, hash_at_build);
}

TEST(Options, DefaultsLeaveTheGroupsAsTheyAre) {
  BuildOptions o;
  o.hlbvh = {.cluster_bits = 9, .cluster_bits_max = 12, .top_bins = 8, .cluster_sah = true};
  o.implicit = {.leaf_size = 4, .quantize = true};
  o.stackless.hash_at_build = true;
  expect_groups(detail::resolve_options(o), o.hlbvh, o.implicit, true);
  expect_groups(detail::resolve_options(BuildOptions{}),
                {.cluster_bits = 15, .cluster_bits_max = 21, .top_bins = 32, .cluster_sah = false},
                {.leaf_size = 0, .quantize = false}, false);
}

TEST(Options, AnOldNameOffItsDefaultWinsOverItsGroup) {
  BuildOptions o;
  o.hlbvh = {.cluster_bits = 9, .cluster_bits_max = 12, .top_bins = 8, .cluster_sah = false};
  o.implicit.leaf_size = 4;
  o.cluster_bits = 11;
  o.cluster_bits_max = 13;
  o.top_bins = 16;
  o.cluster_sah = true;
  o.implicit_leaf_size = 8;
  o.implicit_quantize = true;
  o.stackless_hash = true;
  const BuildOptions r = detail::resolve_options(o);
  expect_groups(r,
                {.cluster_bits = 11, .cluster_bits_max = 13, .top_bins = 16, .cluster_sah = true},
                {.leaf_size = 8, .quantize = true}, true);
  // The old fields read back what was written to them, in copies too.
  const BuildOptions copy = r;
  EXPECT_EQ(copy.cluster_bits, 11u);
  EXPECT_EQ(copy.implicit_leaf_size, 8u);
  EXPECT_TRUE(copy.stackless_hash);
  // Set back to its default, an old name gives way to the group again.
  o.top_bins = 32;
  EXPECT_EQ(detail::resolve_options(o).hlbvh.top_bins, 8u);
}

TEST(Options, OldStatsNamesHoldTheGroupsFigures) {
  Bvh::Stats s;
  s.hlbvh = {.cluster_count = 7, .cluster_bits = 12, .top_depth = 3};
  s.implicit = {.leaf_size = 2, .quantized = true};
  s.stackless = {.hash_ms = 1.5, .hash_bytes = 96, .fallback = true};
  detail::mirror_deprecated(s);
  EXPECT_EQ(s.cluster_count, 7u);
  EXPECT_EQ(s.cluster_bits, 12u);
  EXPECT_EQ(s.top_depth, 3u);
  EXPECT_EQ(s.implicit_leaf_size, 2u);
  EXPECT_TRUE(s.implicit_quantized);
  EXPECT_EQ(s.hash_ms, 1.5);
  EXPECT_EQ(s.hash_bytes, 96u);
  EXPECT_TRUE(s.stackless_fallback);
}

// The old names through build(): the same figures and hits as the new ones, and the old Stats
// names filled after build() and after the first Stackless query makes the pending hash.
TEST(Options, OldNamesBuildTheTreeOfTheNewOnes) {
  Context& ctx = test_context();
  const Mesh mesh = scenes::random_soup(4000, 3, 0.05f);
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < mesh.triangles.size(); i += 5) {
    const glm::uvec3 t = mesh.triangles[i];
    const glm::vec3 c = (mesh.vertices[t.x] + mesh.vertices[t.y] + mesh.vertices[t.z]) / 3.0f;
    rays.push_back({glm::vec3(0.5f, 0.5f, -1.0f), 0.0f, c - glm::vec3(0.5f, 0.5f, -1.0f), 10.0f});
  }
  BuildOptions old_hl{.builder = Builder::Hlbvh, .cluster_bits = 10, .top_bins = 12};
  BuildOptions new_hl{.builder = Builder::Hlbvh, .hlbvh = {.cluster_bits = 10, .top_bins = 12}};
  BuildOptions old_sah{.builder = Builder::Hlbvh, .cluster_bits_max = 14, .cluster_sah = true};
  BuildOptions new_sah{.builder = Builder::Hlbvh,
                       .hlbvh = {.cluster_bits_max = 14, .cluster_sah = true}};
  BuildOptions old_im{
      .builder = Builder::Implicit, .implicit_leaf_size = 4, .implicit_quantize = true};
  BuildOptions new_im{.builder = Builder::Implicit, .implicit = {.leaf_size = 4, .quantize = true}};
  // The hash is a binary tree's (a wide tree has none): width 2.
  BuildOptions old_bk{.width = 2, .stackless_hash = true};
  BuildOptions new_bk{.width = 2, .stackless = {.hash_at_build = true}};
  const struct {
    const char* name;
    BuildOptions old_names, new_names;
  } cases[] = {{"hlbvh", old_hl, new_hl},
               {"cluster_sah", old_sah, new_sah},
               {"implicit", old_im, new_im},
               {"stackless hash", old_bk, new_bk}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    // Binary trees, whose nodes test::download compares bit for bit (a wide tree keeps none).
    BuildOptions old_names = c.old_names, new_names = c.new_names;
    old_names.width = new_names.width = 2;
    const Bvh a = build(ctx, mesh, old_names);
    const Bvh b = build(ctx, mesh, new_names);
    const Bvh plain = build(ctx, mesh, BuildOptions{.builder = new_names.builder, .width = 2});
    const Bvh::Stats& s = a.stats();
    const Bvh::Stats& t = b.stats();
    // The same tree, bit for bit, and the same figures.
    const test::HostTree ta = test::download(ctx, a);
    const test::HostTree tb = test::download(ctx, b);
    ASSERT_GT(ta.nodes.size(), 0u);
    ASSERT_EQ(ta.nodes.size(), tb.nodes.size());
    EXPECT_EQ(std::memcmp(ta.nodes.data(), tb.nodes.data(), ta.nodes.size() * sizeof ta.nodes[0]),
              0);
    EXPECT_EQ(ta.order, tb.order);
    EXPECT_EQ(s.builder, t.builder);
    EXPECT_EQ(s.bytes, t.bytes);
    EXPECT_EQ(s.sah_cost, t.sah_cost);
    EXPECT_EQ(s.stackless.hash_bytes, t.stackless.hash_bytes);
    // The options did something: the defaults give another tree, or no hash yet where build()
    // leaves it to the first Stackless query (where Stackless is the Auto traversal, the gpu
    // kernel shape, build() makes it anyway and hash_at_build changes nothing to see).
    const bool eager =
        detail::resolve_traversal(ctx.impl(), Traversal::Auto) == Traversal::Stackless;
    if (!(eager && new_names.stackless.hash_at_build)) {
      EXPECT_TRUE(plain.stats().sah_cost != t.sah_cost || plain.stats().bytes != t.bytes ||
                  plain.stats().stackless.hash_bytes != t.stackless.hash_bytes);
    }
    const std::vector<Hit> ha = trace(ctx, a, rays);
    const std::vector<Hit> hb = trace(ctx, b, rays);
    ASSERT_EQ(ha.size(), hb.size());
    EXPECT_EQ(std::memcmp(ha.data(), hb.data(), ha.size() * sizeof(Hit)), 0);
    EXPECT_EQ(s.cluster_count, s.hlbvh.cluster_count);
    EXPECT_EQ(s.cluster_bits, s.hlbvh.cluster_bits);
    EXPECT_EQ(s.top_depth, s.hlbvh.top_depth);
    EXPECT_EQ(s.implicit_leaf_size, s.implicit.leaf_size);
    EXPECT_EQ(s.implicit_quantized, s.implicit.quantized);
    EXPECT_EQ(s.hash_ms, s.stackless.hash_ms);
    EXPECT_EQ(s.hash_bytes, s.stackless.hash_bytes);
    EXPECT_EQ(s.stackless_fallback, s.stackless.fallback);
  }
  // A hash that build() left to the first Stackless query: the old names follow it.
  const Bvh lazy = build(ctx, mesh, BuildOptions{.builder = Builder::Apetrei, .width = 2});
  trace(ctx, lazy, rays, TraceOptions{.traversal = Traversal::Stackless});
  EXPECT_GT(lazy.stats().stackless.hash_bytes, 0u);
  EXPECT_EQ(lazy.stats().hash_bytes, lazy.stats().stackless.hash_bytes);
  EXPECT_EQ(lazy.stats().hash_ms, lazy.stats().stackless.hash_ms);
}

}  // namespace
}  // namespace clbvh
