// Traversal of the wide BVHs (BuildOptions::width 4 and 8; kernels/trace/wide.cl): on every
// scene of the traversal suite, every explicit builder and both widths, the wide kernel's
// closest hits equal the binary stack kernel's bit for bit (prim, t, u, v) and both agree with
// the brute-force oracle; the any-hit answers are equal. Plus the SIMD corners: nodes with fewer
// children than lanes (tiny meshes, a leaf root), leaves with fewer triangles than lanes (every
// max_leaf_size), the statistics variant, deep trees, refit, work-group sizes, and what the
// other traversal options do on a wide tree.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "host/bvh_impl.hpp"
#include "lib/oracle.hpp"
#include "lib/trace.hpp"
#include "tests/support/far_triangles.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/stability.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/traversal_cases.hpp"

namespace clbvh {
namespace {

using test::kInf;
using test::ray_mix;
using test::same_hit;

struct WideBuilder {
  const char* name;
  Builder builder;
  bool cluster_sah = false;
};
constexpr WideBuilder kBuilders[] = {
    {"apetrei", Builder::Apetrei}, {"hlbvh", Builder::Hlbvh}, {"hlbvh_sah", Builder::Hlbvh, true}};

BuildOptions options_for(const WideBuilder& b, unsigned width, unsigned leaf = 4) {
  BuildOptions options;
  options.builder = b.builder;
  options.hlbvh.cluster_sah = b.cluster_sah;
  options.width = width;
  options.max_leaf_size = leaf;
  return options;
}

TraceOptions stack_options() {
  TraceOptions t;
  t.traversal = Traversal::Stack;
  t.packets = Packets::Off;
  return t;
}

// Every ray: the wide tree's closest hit equals `binary` (the binary stack kernel's) bit for bit
// and agrees with the oracle's `expected`; its any-hit answer equals `binary_any` and says
// whether the closest hit found something. Reports the first three rays of each difference.
void expect_wide_matches(Context& ctx, const Bvh& wide, const Mesh& mesh,
                         const std::vector<Ray>& rays, const std::vector<Hit>& binary,
                         const std::vector<std::uint8_t>& binary_any,
                         const std::vector<Hit>& expected, const std::string& what) {
  const std::vector<Hit> hits = trace(ctx, wide, rays, stack_options());
  const std::vector<std::uint8_t> any = occluded(ctx, wide, rays, stack_options());
  int reported = 0;
  std::size_t differ = 0, oracle = 0, any_differ = 0;
  for (std::size_t i = 0; i < rays.size(); ++i) {
    const bool same = same_hit(hits[i], binary[i]);
    const bool agrees = ref::agrees_with_oracle(mesh, rays[i], hits[i], expected[i]);
    const bool any_ok = any[i] == binary_any[i] && any[i] == (hits[i].prim != kMiss ? 1 : 0);
    differ += !same;
    oracle += !agrees;
    any_differ += !any_ok;
    if ((!same || !agrees || !any_ok) && reported++ < 3) {
      ADD_FAILURE() << what << ": ray " << i << " " << test::describe(rays[i]) << "\n  wide   "
                    << test::describe(hits[i]) << " occluded " << int{any[i]} << "\n  binary "
                    << test::describe(binary[i]) << " occluded " << int{binary_any[i]}
                    << "\n  oracle " << test::describe(expected[i]);
    }
  }
  EXPECT_EQ(differ, 0u) << what << ": closest hits differ from the binary stack kernel's";
  EXPECT_EQ(oracle, 0u) << what << ": closest hits disagree with the oracle";
  EXPECT_EQ(any_differ, 0u) << what << ": any-hit answers differ";
}

void check_scene(const std::string& name) {
  const test::TraversalCase& c = test::traversal_case(name, 201);
  Context& ctx = test::test_context();
  for (const WideBuilder& b : kBuilders) {
    const Bvh binary = build(ctx, c.mesh, options_for(b, 2));
    ASSERT_EQ(binary.stats().width, 2u);
    const std::vector<Hit> binary_hits = trace(ctx, binary, c.rays, stack_options());
    const std::vector<std::uint8_t> binary_any = occluded(ctx, binary, c.rays, stack_options());
    for (const unsigned width : {4u, 8u}) {
      const Bvh wide = build(ctx, c.mesh, options_for(b, width));
      const auto& s = wide.stats();
      ASSERT_EQ(s.width, width);
      ASSERT_NE(wide.impl().wide(), nullptr);
      const std::string what = name + " (" + b.name + ", width " + std::to_string(width) +
                               ", depth " + std::to_string(s.depth) + ")";
      std::printf(
          "[   NOTE   ] %-44s nodes %6zu leaves %6zu SAH %8.2f (binary %8.2f) %5.1f B/tri\n",
          what.c_str(), s.nodes, s.leaves, s.sah_cost, binary.stats().sah_cost,
          static_cast<double>(s.bytes) / static_cast<double>(s.triangles));
      expect_wide_matches(ctx, wide, c.mesh, c.rays, binary_hits, binary_any, c.expected, what);
    }
  }
}

TEST(WideTrace, MatchesBinaryAndOracleOnIcosphere) { check_scene("icosphere"); }
TEST(WideTrace, MatchesBinaryAndOracleOnRandomSoup) { check_scene("random_soup"); }
TEST(WideTrace, MatchesBinaryAndOracleOnClosedRoom) { check_scene("closed_room"); }
TEST(WideTrace, MatchesBinaryAndOracleOnTeapotInStadium) { check_scene("teapot_in_stadium"); }
TEST(WideTrace, MatchesBinaryAndOracleOnDemoRoom) { check_scene("demo"); }

// Nodes with fewer children than lanes (1 to 9 triangles: a root leaf, a root of 2 .. 8 slots)
// and leaves with fewer triangles than lanes (every leaf size below the width), against the
// oracle bit for bit.
TEST(WideTrace, TinyMeshesAndShortLeaves) {
  Context& ctx = test::test_context();
  for (const std::size_t n : {1u, 2u, 3u, 4u, 5u, 7u, 8u, 9u, 17u, 64u}) {
    const Mesh mesh = scenes::random_soup(n, 300 + static_cast<std::uint32_t>(n), 0.5f);
    const std::vector<Ray> rays = ray_mix(mesh, {0.5f, 0.5f, 3.0f}, 207, {16, 300, 300, 60, 4});
    const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
    const std::vector<std::uint8_t> expected_any = ref::occluded_brute(mesh, rays);
    for (const unsigned width : {4u, 8u}) {
      for (unsigned leaf = 1; leaf <= width; ++leaf) {
        const std::string what = std::to_string(n) + " triangles, width " + std::to_string(width) +
                                 ", max_leaf_size " + std::to_string(leaf);
        const Bvh bvh = build(ctx, mesh, options_for(kBuilders[0], width, leaf));
        ASSERT_EQ(bvh.stats().width, width) << what;
        const std::vector<Hit> hits = trace(ctx, bvh, rays, stack_options());
        const std::vector<std::uint8_t> any = occluded(ctx, bvh, rays, stack_options());
        std::size_t bad = 0;
        for (std::size_t i = 0; i < rays.size(); ++i) {
          const bool ok = same_hit(hits[i], expected[i]) && any[i] == expected_any[i];
          if (!ok && bad++ < 3) {
            ADD_FAILURE() << what << ": ray " << i << " " << test::describe(rays[i]) << "\n  got "
                          << test::describe(hits[i]) << " occluded " << int{any[i]} << "\n  oracle "
                          << test::describe(expected[i]) << " occluded " << int{expected_any[i]};
          }
        }
        EXPECT_EQ(bad, 0u) << what;
      }
    }
  }
}

// The statistics variant answers as the plain kernel and counts the work: at least one node
// (the root) for every valid ray, a leaf's triangles per leaf tested, never more node fetches
// than the binary 2-wide stack visit makes on the same rays.
TEST(WideTrace, StatisticsVariantAnswersAsThePlainKernel) {
  const test::TraversalCase& c = test::traversal_case("closed_room", 202);
  Context& ctx = test::test_context();
  for (const unsigned width : {4u, 8u}) {
    const Bvh bvh = build(ctx, c.mesh, options_for(kBuilders[0], width));
    std::vector<TraversalCounters> counters;
    TraceOptions t = stack_options();
    t.counters = &counters;
    const std::vector<Hit> counted = trace(ctx, bvh, c.rays, t);
    const std::vector<Hit> plain = trace(ctx, bvh, c.rays, stack_options());
    ASSERT_EQ(counters.size(), c.rays.size());
    const Bvh binary = build(ctx, c.mesh, options_for(kBuilders[0], 2));
    std::vector<TraversalCounters> binary_counters;
    TraceOptions tb = stack_options();
    tb.stack_width = 2;
    tb.counters = &binary_counters;
    trace(ctx, binary, c.rays, tb);
    std::uint64_t visits = 0, binary_visits = 0;
    for (std::size_t i = 0; i < c.rays.size(); ++i) {
      EXPECT_TRUE(same_hit(counted[i], plain[i])) << "width " << width << " ray " << i;
      if (!ref::is_degenerate(c.rays[i])) {
        EXPECT_GE(counters[i].node_visits, 1u) << "width " << width << " ray " << i;
      }
      if (counted[i].prim != kMiss) {
        EXPECT_GE(counters[i].triangle_tests, 1u);
      }
      visits += counters[i].node_visits;
      binary_visits += binary_counters[i].node_visits;
    }
    EXPECT_LT(visits, binary_visits) << "width " << width;
  }
}

// Deeper than 63 binary levels: the wide stack is sized from the wide depth, every ray right.
TEST(WideTrace, DeepTrees) {
  Context& ctx = test::test_context();
  const Mesh mesh = test::geometric_series(1024, 2);
  const std::vector<Ray> rays = test::deep_rays(mesh, 208);
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  for (const unsigned width : {4u, 8u}) {
    BuildOptions options = options_for(kBuilders[0], width, 1);
    options.morton_bits = MortonBits::Bits63;
    const Bvh bvh = build(ctx, mesh, options);
    const std::vector<Hit> hits = trace(ctx, bvh, rays, stack_options());
    std::size_t bad = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      bad += !ref::agrees_with_oracle(mesh, rays[i], hits[i], expected[i]);
    }
    std::printf("[   NOTE   ] geometric series, width %u: depth %zu\n", width, bvh.stats().depth);
    EXPECT_EQ(bad, 0u) << "width " << width << ", depth " << bvh.stats().depth;
  }
}

// After refit with moved vertices the wide tree answers for the moved mesh.
TEST(WideTrace, RefitAnswersForTheMovedMesh) {
  Context& ctx = test::test_context();
  Mesh mesh = scenes::icosphere(3);
  const std::vector<Ray> rays = ray_mix(mesh, {0.2f, 0.3f, 3.0f}, 209);
  for (const unsigned width : {4u, 8u}) {
    Bvh bvh = build(ctx, mesh, options_for(kBuilders[1], width));
    Mesh moved = mesh;
    for (std::size_t i = 0; i < moved.vertices.size(); ++i) {
      moved.vertices[i] *= 1.0f + 0.3f * static_cast<float>(i % 7) / 7.0f;
    }
    refit(ctx, bvh, moved.vertices);
    const std::vector<Hit> hits = trace(ctx, bvh, rays, stack_options());
    const std::vector<Hit> expected = ref::trace_brute(moved, rays);
    std::size_t bad = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      bad += !ref::agrees_with_oracle(moved, rays[i], hits[i], expected[i]);
    }
    EXPECT_EQ(bad, 0u) << "width " << width;
  }
}

// Every traversal option gives the same hits on a wide tree: Stackless runs the wide stack
// kernel (Stats::stackless.fallback), packets and stack_width do not apply, and work-group
// sizes do not change an answer.
TEST(WideTrace, OtherTraversalOptionsAndLocalSizesAgree) {
  const test::TraversalCase& c = test::traversal_case("teapot_in_stadium", 203);
  Context& ctx = test::test_context();
  for (const unsigned width : {4u, 8u}) {
    const Bvh bvh = build(ctx, c.mesh, options_for(kBuilders[0], width));
    EXPECT_TRUE(bvh.stats().stackless.fallback);
    EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u);
    const std::vector<Hit> base = trace(ctx, bvh, c.rays, stack_options());
    std::vector<TraceOptions> variants;
    for (const Traversal traversal : {Traversal::Auto, Traversal::Stackless}) {
      TraceOptions t;
      t.traversal = traversal;
      variants.push_back(t);
    }
    TraceOptions packets = stack_options();
    packets.packets = Packets::On;
    variants.push_back(packets);
    for (const unsigned stack_width : {2u, 4u}) {
      TraceOptions t = stack_options();
      t.stack_width = stack_width;
      variants.push_back(t);
    }
    for (const std::size_t local : {1u, 7u, 64u}) {
      TraceOptions t = stack_options();
      t.local_size = local;
      variants.push_back(t);
    }
    for (std::size_t v = 0; v < variants.size(); ++v) {
      const std::vector<Hit> hits = trace(ctx, bvh, c.rays, variants[v]);
      std::size_t differ = 0;
      for (std::size_t i = 0; i < c.rays.size(); ++i) differ += !same_hit(hits[i], base[i]);
      EXPECT_EQ(differ, 0u) << "width " << width << ", variant " << v;
    }
  }
}

// The packet kernel over wide trees (trace/wide_packet.cl) answers as the one-ray kernel bit
// for bit, and as the oracle: coherent camera rays; packets whose lanes diverge completely (the
// suite's random rays in random order); packets with NaN and otherwise invalid lanes among
// valid ones; a query whose last packet is partial.
TEST(WideTrace, PacketsAnswerAsOneRayPerWorkItem) {
  const test::TraversalCase& c = test::traversal_case("demo", 204);
  Context& ctx = test::test_context();
  std::vector<Ray> rays = c.rays;
  std::shuffle(rays.begin() + 4096, rays.end(), std::mt19937(5));  // after the camera rays
  for (std::size_t i = 0; i < rays.size(); i += 13) {
    rays[i].origin.x = i % 2 == 0 ? test::kNaN : rays[i].origin.x;
    if (i % 3 == 0) rays[i].tmin = rays[i].tmax + 1.0f;  // tmin > tmax: misses by definition
  }
  rays.resize(rays.size() - 3);  // a partial last packet
  const std::vector<Hit> expected = ref::trace_brute(c.mesh, rays);
  TraceOptions on = stack_options();
  on.packets = Packets::On;
  for (const unsigned width : {4u, 8u}) {
    const Bvh bvh = build(ctx, c.mesh, options_for(kBuilders[1], width));
    ASSERT_TRUE(detail::use_packets(ctx.impl(), bvh.impl(), rays, on));
    const std::vector<Hit> one = trace(ctx, bvh, rays, stack_options());
    const std::vector<Hit> packed = trace(ctx, bvh, rays, on);
    const std::vector<std::uint8_t> one_any = occluded(ctx, bvh, rays, stack_options());
    const std::vector<std::uint8_t> packed_any = occluded(ctx, bvh, rays, on);
    std::size_t differ = 0, oracle = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      const bool same = same_hit(packed[i], one[i]) && packed_any[i] == one_any[i];
      const bool agrees = ref::agrees_with_oracle(c.mesh, rays[i], packed[i], expected[i]);
      if ((!same || !agrees) && differ + oracle < 3) {
        ADD_FAILURE() << "width " << width << ": ray " << i << " " << test::describe(rays[i])
                      << "\n  packet " << test::describe(packed[i]) << " occluded "
                      << int{packed_any[i]} << "\n  one    " << test::describe(one[i])
                      << " occluded " << int{one_any[i]} << "\n  oracle "
                      << test::describe(expected[i]);
      }
      differ += !same;
      oracle += !agrees;
    }
    EXPECT_EQ(differ, 0u) << "width " << width;
    EXPECT_EQ(oracle, 0u) << "width " << width;
  }
}

// The empty mesh and an empty query on a wide tree.
TEST(WideTrace, EmptyMeshAndEmptyQuery) {
  Context& ctx = test::test_context();
  BuildOptions options;
  options.width = 8;
  const Bvh empty = build(ctx, Mesh{}, options);
  const std::vector<Ray> one = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}};
  EXPECT_TRUE(same_hit(trace(ctx, empty, one)[0], ref::kNoHit));
  const Bvh bvh = build(ctx, scenes::icosphere(1), options);
  EXPECT_TRUE(trace(ctx, bvh, std::vector<Ray>{}).empty());
  EXPECT_EQ(occluded(ctx, bvh, one)[0], 1);
}

// ---- Compressed 8-wide nodes (BuildOptions::wide.compress) ---------------------------------

// Both kernels (one ray per work-item, packets) and both queries on `comp` answer as on `full`
// (the same tree uncompressed) bit for bit, and the closest hits agree with the oracle's.
void expect_compressed_matches(Context& ctx, const Bvh& comp, const Bvh& full, const Mesh& mesh,
                               const std::vector<Ray>& rays, const std::vector<Hit>& expected,
                               const std::string& what) {
  for (const Packets packets : {Packets::Off, Packets::On}) {
    TraceOptions t = stack_options();
    t.packets = packets;
    const std::string how = what + (packets == Packets::On ? ", packets" : ", one ray per item");
    const std::vector<Hit> hits = trace(ctx, comp, rays, t);
    const std::vector<Hit> want = trace(ctx, full, rays, t);
    const std::vector<std::uint8_t> any = occluded(ctx, comp, rays, t);
    const std::vector<std::uint8_t> want_any = occluded(ctx, full, rays, t);
    std::size_t differ = 0, oracle = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      const bool same = same_hit(hits[i], want[i]) && any[i] == want_any[i];
      const bool agrees = ref::agrees_with_oracle(mesh, rays[i], hits[i], expected[i]);
      if ((!same || !agrees) && differ + oracle < 3) {
        ADD_FAILURE() << how << ": ray " << i << " " << test::describe(rays[i]) << "\n  compressed "
                      << test::describe(hits[i]) << " occluded " << int{any[i]} << "\n  full       "
                      << test::describe(want[i]) << " occluded " << int{want_any[i]}
                      << "\n  oracle     " << test::describe(expected[i]);
      }
      differ += !same;
      oracle += !agrees;
    }
    EXPECT_EQ(differ, 0u) << how << ": answers differ from the uncompressed tree's";
    EXPECT_EQ(oracle, 0u) << how << ": closest hits disagree with the oracle";
  }
}

BuildOptions compressed_for(const WideBuilder& b) {
  BuildOptions options = options_for(b, 8);
  options.wide.compress = true;
  return options;
}

void check_compressed_scene(const std::string& name) {
  const test::TraversalCase& c = test::traversal_case(name, 201);
  Context& ctx = test::test_context();
  for (const WideBuilder& b : kBuilders) {
    const Bvh comp = build(ctx, c.mesh, compressed_for(b));
    ASSERT_TRUE(comp.stats().wide.compressed) << name << " " << b.name;
    const Bvh full = build(ctx, c.mesh, options_for(b, 8));
    std::printf(
        "[   NOTE   ] %-30s compressed: SAH %8.2f (full %8.2f) %5.1f B/tri (full %5.1f)\n",
        (name + " (" + b.name + ")").c_str(), comp.stats().sah_cost, full.stats().sah_cost,
        static_cast<double>(comp.stats().bytes) / static_cast<double>(c.mesh.triangles.size()),
        static_cast<double>(full.stats().bytes) / static_cast<double>(c.mesh.triangles.size()));
    expect_compressed_matches(ctx, comp, full, c.mesh, c.rays, c.expected,
                              name + " (" + b.name + ")");
  }
}

TEST(WideTrace, CompressedMatchesFullAndOracleOnIcosphere) { check_compressed_scene("icosphere"); }
TEST(WideTrace, CompressedMatchesFullAndOracleOnRandomSoup) {
  check_compressed_scene("random_soup");
}
TEST(WideTrace, CompressedMatchesFullAndOracleOnClosedRoom) {
  check_compressed_scene("closed_room");
}
TEST(WideTrace, CompressedMatchesFullAndOracleOnTeapotInStadium) {
  check_compressed_scene("teapot_in_stadium");
}
TEST(WideTrace, CompressedMatchesFullAndOracleOnDemoRoom) { check_compressed_scene("demo"); }

// After refit with moved vertices the compressed tree answers as the full tree refit alike and
// as the oracle for the moved mesh.
TEST(WideTrace, CompressedRefitAnswersForTheMovedMesh) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::icosphere(3);
  const std::vector<Ray> rays = ray_mix(mesh, {0.2f, 0.3f, 3.0f}, 211);
  Mesh moved = mesh;
  for (std::size_t i = 0; i < moved.vertices.size(); ++i) {
    moved.vertices[i] *= 1.0f + 0.3f * static_cast<float>(i % 7) / 7.0f;
  }
  const std::vector<Hit> expected = ref::trace_brute(moved, rays);
  for (const WideBuilder& b : kBuilders) {
    Bvh comp = build(ctx, mesh, compressed_for(b));
    Bvh full = build(ctx, mesh, options_for(b, 8));
    refit(ctx, comp, moved.vertices);
    refit(ctx, full, moved.vertices);
    EXPECT_TRUE(comp.stats().wide.compressed) << b.name;
    expect_compressed_matches(ctx, comp, full, moved, rays, expected,
                              std::string("refit (") + b.name + ")");
  }
}

// A scene beyond the grid (two triangles at x = -/+1.7e38) keeps the full nodes and traces as
// the oracle, with the uncompressed kernels.
TEST(WideTrace, CompressedFallbackAnswersAsTheOracle) {
  Context& ctx = test::test_context();
  const Mesh mesh = test::sphere_with_far_triangles(1.7e38f);
  std::vector<Ray> rays = ray_mix(scenes::icosphere(2), {0.2f, 0.3f, 3.0f}, 212);
  for (const float x : {-1.7e38f, 1.7e38f}) {  // and rays at the far triangles
    rays.push_back({{x * 0.995f, 0.2f, 5.0f}, 0.0f, {0, 0, -1}, kInf});
    rays.push_back({{x * 0.995f, 0.2f, 0.2f}, 0.0f, {x > 0 ? -1.0f : 1.0f, 0, 0}, kInf});
  }
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  for (const WideBuilder& b : kBuilders) {
    const Bvh comp = build(ctx, mesh, compressed_for(b));
    EXPECT_FALSE(comp.stats().wide.compressed) << b.name;
    const Bvh full = build(ctx, mesh, options_for(b, 8));
    expect_compressed_matches(ctx, comp, full, mesh, rays, expected,
                              std::string("beyond the grid (") + b.name + ")");
  }
}

}  // namespace
}  // namespace clbvh
