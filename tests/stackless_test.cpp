// The Binder-Keller stackless traversal (kernels/trace/stackless.cl, lib/stackless.cpp):
//   Stackless.*   the kernel against the stack kernel (the same prim and t, u, v bits on every
//                 ray; the same any-hit answer) and both against the brute-force oracle, on
//                 every procedural scene, builder and leaf size, plus deep trees and refit;
//   PerfectHash.* the key -> node hash: every reachable node's key finds that node through
//                 distinct table slots, cost reported;
//   BkKeys.*      the key/trail arithmetic in a CPU walker against a CPU stack walker, on all
//                 small tree shapes, random trees and one-sided chains.
#include "lib/stackless.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <limits>
#include <map>
#include <string>
#include <unordered_map>
#include <vector>

#include "host/bvh_impl.hpp"
#include "lib/oracle.hpp"
#include "lib/random.hpp"
#include "lib/workspace.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/stability.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/traversal_cases.hpp"
#include "tests/support/tree_check.hpp"

namespace clbvh {
namespace {

// Every tree here is binary (BuildOptions::width 2, test::binary()): a wide tree has no
// Binder-Keller hash and runs the wide stack kernel for Traversal::Stackless.

// The ray helpers, hit comparison and deep-tree scenes are shared with the other traversal
// tests (tests/support/rays.hpp, tests/support/stability.hpp).
using test::deep_rays;
using test::geometric_series;
using test::kInf;
using test::same_hit;

// The scenes, rays and the stackless-against-stack check are shared with the implicit-tree
// tests (tests/support/traversal_cases.hpp); these tests' rays come from seeds 101 to 105.
using test::expect_stackless_matches_stack;
using test::ray_mix;
using Case = test::TraversalCase;

const Case& scene_case(const std::string& name) { return test::traversal_case(name, 101); }

TraceOptions with(Traversal traversal) {
  TraceOptions options;
  options.traversal = traversal;
  return options;
}

struct BuilderCase {
  const char* name;
  Builder builder;
};
constexpr BuilderCase kBuilders[] = {{"apetrei", Builder::Apetrei}, {"hlbvh", Builder::Hlbvh}};

// Stackless with the given visit width against the Stack kernel, closest and any hit, on
// `rays`; `ctx` may be a Context whose kernels have a smaller postponed-node cache.
void expect_width_matches_stack(Context& ctx, const Bvh& bvh, std::span<const Ray> rays,
                                unsigned width, const std::string& what) {
  TraceOptions bk = with(Traversal::Stackless);
  bk.stack_width = width;
  const TraceOptions stack = with(Traversal::Stack);
  const std::vector<Hit> want = trace(ctx, bvh, rays, stack);
  const std::vector<Hit> got = trace(ctx, bvh, rays, bk);
  const std::vector<std::uint8_t> want_any = occluded(ctx, bvh, rays, stack);
  const std::vector<std::uint8_t> got_any = occluded(ctx, bvh, rays, bk);
  ASSERT_EQ(got.size(), rays.size()) << what;
  std::size_t differ = 0, any_differ = 0;
  for (std::size_t i = 0; i < rays.size(); ++i) {
    if (!same_hit(got[i], want[i]) && ++differ <= 3) {
      ADD_FAILURE() << what << ", width " << width << ": ray " << i << " stackless prim "
                    << got[i].prim << " t " << got[i].t << ", stack prim " << want[i].prim << " t "
                    << want[i].t;
    }
    any_differ += got_any[i] != want_any[i];
  }
  EXPECT_EQ(differ, 0u) << what << ", width " << width;
  EXPECT_EQ(any_differ, 0u) << what << ", width " << width << ": any-hit answers";
}

void check_scene(const std::string& name) {
  const Case& c = scene_case(name);
  std::size_t hits = 0;
  for (const Hit& h : c.expected) hits += h.prim != kMiss;
  ASSERT_GT(hits, c.rays.size() / 4) << name << ": too few rays hit to test anything";
  Context& ctx = test::test_context();
  for (const BuilderCase& b : kBuilders) {
    for (const unsigned leaf : {1u, 4u}) {
      BuildOptions options = test::binary();
      options.builder = b.builder;
      options.max_leaf_size = leaf;
      const Bvh bvh = build(ctx, c.mesh, options);
      ASSERT_FALSE(bvh.stats().stackless.fallback) << name;
      const std::string what = name + " (" + b.name + ", max_leaf_size " + std::to_string(leaf) +
                               ", depth " + std::to_string(bvh.stats().depth) + ")";
      expect_stackless_matches_stack(ctx, bvh, c.mesh, c.rays, c.expected, what);
      // Both visits (the line above runs the kernel shape's default width only).
      for (const unsigned width : {2u, 4u}) {
        expect_width_matches_stack(ctx, bvh, c.rays, width, what);
      }
    }
  }
}

TEST(Stackless, MatchesStackAndOracleOnIcosphere) { check_scene("icosphere"); }
TEST(Stackless, MatchesStackAndOracleOnRandomSoup) { check_scene("random_soup"); }
TEST(Stackless, MatchesStackAndOracleOnClosedRoom) { check_scene("closed_room"); }
TEST(Stackless, MatchesStackAndOracleOnTeapotInStadium) { check_scene("teapot_in_stadium"); }
TEST(Stackless, MatchesStackAndOracleOnDemoRoom) { check_scene("demo"); }

// The statistics variant answers as the plain one, tests exactly the triangles the binary stack
// visit tests (the re-test at backtracking only skips subtrees whose boxes the stack kernel finds
// missed), and fetches no more nodes: fewer for closest hits (the re-test culls), exactly as
// many for any hits (their t never shrinks, so nothing postponed can be culled).
TEST(Stackless, StatisticsVariantCountsNoMoreThanTheStack) {
  const Case& c = scene_case("closed_room");
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, c.mesh, test::binary());
  for (const bool any : {false, true}) {
    std::vector<TraversalCounters> stack_counts, bk_counts;
    TraceOptions stack = with(Traversal::Stack);
    stack.stack_width = 2;  // the binary visit: the same nodes in the same order, less culling
    TraceOptions bk = with(Traversal::Stackless);
    bk.stack_width = 2;  // the binary stackless visit (the 4-wide one: WideVisit* below)
    stack.counters = &stack_counts;
    bk.counters = &bk_counts;
    if (any) {
      EXPECT_EQ(occluded(ctx, bvh, c.rays, bk), occluded(ctx, bvh, c.rays));
      occluded(ctx, bvh, c.rays, stack);
    } else {
      const std::vector<Hit> plain = trace(ctx, bvh, c.rays);
      const std::vector<Hit> counted = trace(ctx, bvh, c.rays, bk);
      for (std::size_t i = 0; i < plain.size(); ++i) ASSERT_TRUE(same_hit(plain[i], counted[i]));
      trace(ctx, bvh, c.rays, stack);
    }
    ASSERT_EQ(bk_counts.size(), c.rays.size());
    std::size_t bk_visits = 0, stack_visits = 0;
    for (std::size_t i = 0; i < c.rays.size(); ++i) {
      ASSERT_EQ(bk_counts[i].triangle_tests, stack_counts[i].triangle_tests) << any << " " << i;
      if (any) {
        ASSERT_EQ(bk_counts[i].node_visits, stack_counts[i].node_visits) << i;
      } else {
        ASSERT_LE(bk_counts[i].node_visits, stack_counts[i].node_visits) << i;
      }
      bk_visits += bk_counts[i].node_visits;
      stack_visits += stack_counts[i].node_visits;
    }
    EXPECT_GT(bk_visits, c.rays.size());
    if (!any) {
      EXPECT_LT(bk_visits, stack_visits) << "the re-test at backtracking never culled";
    }
    std::printf("[   NOTE   ] %s: node visits per ray stackless %.2f, stack %.2f\n",
                any ? "occluded" : "trace", double(bk_visits) / double(c.rays.size()),
                double(stack_visits) / double(c.rays.size()));
  }
}

TEST(Stackless, LocalSizesAgree) {
  const Case& c = scene_case("random_soup");
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, c.mesh, test::binary());
  const std::span<const Ray> rays = std::span<const Ray>(c.rays).first(c.rays.size() - 5);
  const std::vector<Hit> reference = trace(ctx, bvh, rays, with(Traversal::Stack));
  for (const std::size_t local : {1u, 16u, 128u}) {
    TraceOptions options = with(Traversal::Stackless);
    options.local_size = local;
    const std::vector<Hit> hits = trace(ctx, bvh, rays, options);
    std::size_t differ = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) differ += !same_hit(hits[i], reference[i]);
    EXPECT_EQ(differ, 0u) << "local size " << local;
    EXPECT_EQ(occluded(ctx, bvh, rays, options), occluded(ctx, bvh, rays, with(Traversal::Stack)))
        << "local size " << local;
  }
}

// With the cpu kernel shape build() leaves the hash to the first Stackless query: a Stack query
// does not make it, the first Stackless one does (and Stats then count it), later ones reuse
// it; with BuildOptions::stackless.hash_at_build build() makes the same hash itself.
TEST(Stackless, HashIsMadeByTheFirstStacklessQueryOnCpus) {
  Context& ctx = test::test_context();
  if (ctx.kernel_shape() != KernelShape::Cpu) GTEST_SKIP() << "the cpu kernel shape's default";
  const Case& c = scene_case("closed_room");
  const Bvh bvh = build(ctx, c.mesh, test::binary());
  EXPECT_TRUE(bvh.impl().binary()->hash.pending);
  EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u);
  EXPECT_EQ(bvh.stats().stackless.hash_ms, 0.0);
  const std::size_t bytes = bvh.stats().bytes;
  const std::vector<Hit> stack = trace(ctx, bvh, c.rays, with(Traversal::Stack));
  EXPECT_TRUE(bvh.impl().binary()->hash.pending) << "a Stack query made the hash";
  const std::vector<Hit> first = trace(ctx, bvh, c.rays, with(Traversal::Stackless));
  EXPECT_FALSE(bvh.impl().binary()->hash.pending);
  EXPECT_FALSE(bvh.stats().stackless.fallback);
  EXPECT_GT(bvh.stats().stackless.hash_bytes, 0u);
  EXPECT_GT(bvh.stats().stackless.hash_ms, 0.0);
  EXPECT_EQ(bvh.stats().bytes, bytes + bvh.stats().stackless.hash_bytes);
  const std::uint32_t seed = bvh.impl().binary()->hash.bucket_seed;
  const std::vector<std::uint8_t> any = occluded(ctx, bvh, c.rays, with(Traversal::Stackless));
  EXPECT_EQ(bvh.impl().binary()->hash.bucket_seed, seed);
  std::size_t differ = 0;
  for (std::size_t i = 0; i < first.size(); ++i) differ += !same_hit(first[i], stack[i]);
  EXPECT_EQ(differ, 0u);
  EXPECT_EQ(any, occluded(ctx, bvh, c.rays, with(Traversal::Stack)));

  BuildOptions eager = test::binary();
  eager.stackless.hash_at_build = true;
  const Bvh made = build(ctx, c.mesh, eager);
  EXPECT_FALSE(made.impl().binary()->hash.pending);
  EXPECT_EQ(made.stats().stackless.hash_bytes, bvh.stats().stackless.hash_bytes);
  EXPECT_EQ(made.stats().bytes, bvh.stats().bytes);
  EXPECT_EQ(made.impl().binary()->hash.table_size, bvh.impl().binary()->hash.table_size);
}

// Trees without a hash (implicit: its keys are node indices; wide: no Binder-Keller keys;
// empty: no node) go through the hash's entry points unchanged, as the benchmarks call them for
// every builder: no hash is made, nothing is read from a binary tree they do not have, and a
// lookup is an Error.
TEST(Stackless, TreesWithoutAHashPassThroughItsEntryPoints) {
  Context& ctx = test::test_context();
  const Case& c = scene_case("closed_room");
  BuildOptions implicit;
  implicit.builder = Builder::Implicit;
  BuildOptions wide;
  wide.width = 4;
  const Bvh trees[] = {build(ctx, c.mesh, implicit), build(ctx, c.mesh, wide), build(ctx, Mesh{})};
  for (const Bvh& bvh : trees) {
    const Bvh::Stats before = bvh.stats();
    EXPECT_EQ(bvh.impl().binary(), nullptr);
    EXPECT_NO_THROW(
        detail::ensure_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()), bvh.impl()));
    EXPECT_EQ(bvh.stats().bytes, before.bytes);
    EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u);
    const std::uint64_t key = 1;
    EXPECT_THROW(detail::stackless_lookup(ctx.impl(), bvh.impl(), std::span(&key, 1)), Error);
  }
}

// Refit keeps the topology, so the hash built by build() stays valid for the moved triangles.
TEST(Stackless, RefitKeepsTheHash) {
  Context& ctx = test::test_context();
  Mesh mesh = scenes::icosphere(3);
  for (const BuilderCase& b : kBuilders) {
    BuildOptions options = test::binary();
    options.builder = b.builder;
    options.stackless.hash_at_build = true;
    Bvh bvh = build(ctx, mesh, options);
    const std::size_t hash_bytes = bvh.stats().stackless.hash_bytes;
    ASSERT_GT(hash_bytes, 0u) << b.name;
    Mesh moved = mesh;
    for (glm::vec3& v : moved.vertices) v = v * glm::vec3(1.5f, 0.7f, 1.0f) + glm::vec3(0.2f, 0, 0);
    refit(ctx, bvh, moved.vertices);
    EXPECT_EQ(bvh.stats().stackless.hash_bytes, hash_bytes);
    const std::vector<Ray> rays = ray_mix(moved, {0.5f, 2.0f, 3.0f}, 106);
    expect_stackless_matches_stack(ctx, bvh, moved, rays, ref::trace_brute(moved, rays),
                                   std::string("refit ") + b.name);
  }
}

// 0, 1, 2, 3 and 5 triangles: no internal node (no hash at all) or a handful.
TEST(Stackless, TinyMeshes) {
  Context& ctx = test::test_context();
  const Bvh empty = build(ctx, Mesh{});
  EXPECT_EQ(empty.stats().stackless.hash_bytes, 0u);
  const std::vector<Ray> one = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}};
  EXPECT_TRUE(same_hit(trace(ctx, empty, one)[0], ref::kNoHit));
  for (const std::size_t n : {1u, 2u, 3u, 5u}) {
    const Mesh mesh = scenes::random_soup(n, 40 + static_cast<std::uint32_t>(n), 0.5f);
    const std::vector<Ray> rays = ray_mix(mesh, {0.5f, 0.5f, 3.0f}, 107);
    for (const unsigned leaf : {1u, 4u}) {
      BuildOptions options = test::binary();
      options.max_leaf_size = leaf;
      const Bvh bvh = build(ctx, mesh, options);
      if (bvh.impl().info.root_count > 0) {
        EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u);
      }
      expect_stackless_matches_stack(
          ctx, bvh, mesh, rays, ref::trace_brute(mesh, rays),
          std::to_string(n) + " triangles, max_leaf_size " + std::to_string(leaf));
    }
  }
}

// --- Deep trees ------------------------------------------------------------------------------

// Checks a deep tree on every ray: stackless (whatever it runs) and stack against the oracle.
void check_deep(const Mesh& mesh, const BuildOptions& options, const std::string& what,
                bool want_fallback) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, mesh, options);
  const auto& s = bvh.stats();
  std::printf("[   NOTE   ] %s: depth %zu, stackless_fallback %d, hash %zu bytes, %.3f ms\n",
              what.c_str(), s.depth, int{s.stackless.fallback}, s.stackless.hash_bytes,
              s.stackless.hash_ms);
  EXPECT_EQ(s.stackless.fallback, s.depth > detail::kMaxStacklessDepth) << what;
  EXPECT_EQ(s.stackless.fallback, want_fallback) << what << ": depth " << s.depth;
  if (s.stackless.fallback) {
    EXPECT_EQ(s.stackless.hash_bytes, 0u);
  }
  const std::vector<Ray> rays = deep_rays(mesh, 108);
  expect_stackless_matches_stack(ctx, bvh, mesh, rays, ref::trace_brute(mesh, rays), what);
}

// Deeper than 63 levels: Stats reports the fallback to the stack kernel, and every ray is
// still right.
TEST(Stackless, TreeDeeperThan63LevelsFallsBackToTheStack) {
  BuildOptions options = test::binary();
  options.morton_bits = MortonBits::Bits63;
  options.max_leaf_size = 1;
  check_deep(geometric_series(1024, 2), options, "geometric series, 1024 at the corner", true);
}

// Just within the limit: 57 to 63 levels run the stackless kernel, keys up to 63 bits.
TEST(Stackless, TreesUpToTheDepthLimitStayStackless) {
  BuildOptions options = test::binary();
  options.morton_bits = MortonBits::Bits63;
  Context& ctx = test::test_context();
  bool at_limit = false;
  for (const std::uint32_t group : {1u, 2u, 4u, 8u, 16u, 32u, 64u}) {
    for (const unsigned leaf : {1u, 4u}) {
      options.max_leaf_size = leaf;
      const Mesh mesh = geometric_series(group, 1);
      const std::size_t depth = build(ctx, mesh, options).stats().depth;
      if (depth > detail::kMaxStacklessDepth) continue;
      at_limit |= depth == detail::kMaxStacklessDepth;
      check_deep(mesh, options,
                 "geometric series, group " + std::to_string(group) + ", max_leaf_size " +
                     std::to_string(leaf),
                 false);
    }
  }
  EXPECT_TRUE(at_limit) << "no tree of exactly " << detail::kMaxStacklessDepth << " levels";
}

// --- The 4-wide visit (TraceOptions::stack_width 4, the cpu shape's default) ----------------

// The 4-wide visit with a cache of one entry (the default is 4), so that most backtracking
// goes through the hash and its re-test, including to a postponed other child (which then
// takes all its children, a leaf intersected before included): the same hits.
TEST(Stackless, WideVisitWithSmallCachesMatchesTheStack) {
  for (const unsigned cache : {1u}) {
    ContextOptions options;
    options.build_options = "-DCLBVH_BK_CACHE=" + std::to_string(cache);
    Context ctx(options);
    for (const char* name : {"random_soup", "closed_room", "teapot_in_stadium"}) {
      const Case& c = scene_case(name);
      for (const unsigned leaf : {1u, 4u}) {
        BuildOptions build_options;
        build_options.max_leaf_size = leaf;
        const Bvh bvh = build(ctx, c.mesh, build_options);
        expect_width_matches_stack(ctx, bvh, c.rays, 4,
                                   std::string(name) + ", cache " + std::to_string(cache) +
                                       ", max_leaf_size " + std::to_string(leaf));
      }
    }
  }
}

// The 4-wide visit descends two levels at a time: trees of every depth up to the limit, whose
// leaves lie at odd and even depths and whose one-sided chains (a geometric series puts one
// triangle per level beside the rest) give visits with one internal child, and the limit
// itself, where a two-level descent reaches the deepest internal level (keys of 63 bits).
TEST(Stackless, WideVisitOnDeepTreesAndChainsUpToTheDepthLimit) {
  BuildOptions options;
  options.morton_bits = MortonBits::Bits63;
  Context& ctx = test::test_context();
  std::size_t odd = 0, even = 0;
  for (const std::uint32_t group : {1u, 2u, 3u, 4u, 8u, 16u, 32u, 64u}) {
    for (const unsigned leaf : {1u, 2u, 4u}) {
      options.max_leaf_size = leaf;
      const Mesh mesh = geometric_series(group, 1);
      const Bvh bvh = build(ctx, mesh, options);
      const std::size_t depth = bvh.stats().depth;
      if (depth > detail::kMaxStacklessDepth) continue;
      (depth % 2 == 0 ? even : odd) += 1;
      const std::vector<Ray> rays = deep_rays(mesh, 109);
      for (const unsigned width : {2u, 4u}) {
        expect_width_matches_stack(ctx, bvh, rays, width,
                                   "geometric series, group " + std::to_string(group) +
                                       ", max_leaf_size " + std::to_string(leaf) + ", depth " +
                                       std::to_string(depth));
      }
    }
  }
  EXPECT_GT(odd, 0u) << "no tree of odd depth";
  EXPECT_GT(even, 0u) << "no tree of even depth";
}

// --- The perfect hash ------------------------------------------------------------------------

// The key of every internal node reachable from the root, by a plain breadth-first walk (root
// 1, children key * 2 + side), and whether both its children are internal (then one of them
// can be postponed, and backtracking to it looks this node up: it is hashed).
struct NodeKey {
  std::uint64_t key;
  std::uint32_t node;
  bool hashed;
};

std::vector<NodeKey> cpu_keys(const test::HostTree& tree) {
  std::vector<NodeKey> keys;
  if (tree.info.root_count != 0 || tree.info.root == CLBVH_INVALID) return keys;
  keys.push_back({1, tree.info.root, false});
  for (std::size_t next = 0; next < keys.size(); ++next) {
    const NodeKey at = keys[next];
    const detail::BvhChild* c = tree.nodes[at.node].child;
    const bool inner[2] = {c[0].count == 0 && c[0].ref != CLBVH_INVALID,
                           c[1].count == 0 && c[1].ref != CLBVH_INVALID};
    keys[next].hashed = inner[0] && inner[1];
    for (std::uint32_t side = 0; side < 2; ++side) {
      if (inner[side]) keys.push_back({at.key * 2 + side, c[side].ref, false});
    }
  }
  return keys;
}

// Every hashed node's key finds that node, through its own table slot (or its bucket's head).
// The hashed nodes are the reachable internal nodes with two internal children: exactly the
// parents of the nodes backtracking can reach.
void expect_hash_finds_every_node(Context& ctx, const Bvh& bvh, const Mesh& mesh,
                                  const std::string& what) {
  detail::ensure_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()),
                                bvh.impl());  // left to the first query on CPUs
  const test::HostTree tree = test::download(ctx, bvh);
  ASSERT_EQ(test::check_tree(mesh, tree, false), "") << what;
  const auto all = cpu_keys(tree);
  ASSERT_EQ(all.size(), bvh.stats().nodes) << what;
  std::vector<NodeKey> keys;
  for (const NodeKey& k : all) {
    if (k.hashed) keys.push_back(k);
  }
  const detail::BvhImpl& b = bvh.impl();
  if (all.empty()) {
    EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u) << what;
    return;
  }
  ASSERT_FALSE(bvh.stats().stackless.fallback) << what;
  EXPECT_LE(keys.size(), b.binary()->hash.buckets) << what;
  std::vector<std::uint64_t> just_keys;
  for (const NodeKey& k : keys) just_keys.push_back(k.key);
  const auto found = detail::stackless_lookup(ctx.impl(), b, just_keys);
  std::vector<bool> used(b.binary()->hash.table_size, false);
  std::size_t wrong = 0, collisions = 0, in_heads = 0;
  for (std::size_t i = 0; i < keys.size(); ++i) {
    if (found[i].node != keys[i].node && ++wrong <= 3) {
      ADD_FAILURE() << what << ": key " << keys[i].key << " found node " << found[i].node
                    << ", not " << keys[i].node;
    }
    if (found[i].position == CLBVH_INVALID) {  // the only key of its bucket, kept in the head
      ++in_heads;
      continue;
    }
    ASSERT_LT(found[i].position, b.binary()->hash.table_size) << what;
    collisions += used[found[i].position];
    used[found[i].position] = true;
  }
  EXPECT_EQ(wrong, 0u) << what;
  EXPECT_EQ(collisions, 0u) << what;
  // The table holds exactly the other keys' nodes; the other slots are empty.
  std::vector<std::uint32_t> table(b.binary()->hash.table_size);
  ctx.impl().read(b.binary()->hash.table, table.data(), table.size() * 4, "table");
  std::size_t filled = 0;
  for (const std::uint32_t x : table) filled += x != CLBVH_INVALID;
  EXPECT_EQ(filled + in_heads, keys.size()) << what;
  const auto& s = bvh.stats();
  EXPECT_GT(s.stackless.hash_ms, 0.0) << what;
  EXPECT_EQ(s.stackless.hash_bytes,
            b.binary()->hash.heads.capacity + b.binary()->hash.table.capacity)
      << what;
  EXPECT_GE(s.bytes, s.stackless.hash_bytes + b.binary()->nodes.capacity) << what;
}

TEST(PerfectHash, EveryKeyFindsItsNodeOnEveryTreeOfTheSuite) {
  Context& ctx = test::test_context();
  for (const char* name :
       {"icosphere", "random_soup", "closed_room", "teapot_in_stadium", "demo"}) {
    const Case& c = scene_case(name);
    for (const BuilderCase& b : kBuilders) {
      for (const unsigned leaf : {1u, 4u}) {
        BuildOptions options = test::binary();
        options.builder = b.builder;
        options.max_leaf_size = leaf;
        expect_hash_finds_every_node(
            ctx, build(ctx, c.mesh, options), c.mesh,
            std::string(name) + " " + b.name + " leaf " + std::to_string(leaf));
      }
    }
  }
  for (const std::size_t n : {2u, 3u, 17u, 255u, 256u, 257u, 1000u, 4097u}) {
    const Mesh mesh = scenes::random_soup(n, static_cast<std::uint32_t>(n), 0.2f);
    for (const BuilderCase& b : kBuilders) {
      BuildOptions options = test::binary();
      options.builder = b.builder;
      options.max_leaf_size = 1;
      expect_hash_finds_every_node(ctx, build(ctx, mesh, options), mesh,
                                   "soup " + std::to_string(n) + " " + b.name);
    }
  }
  BuildOptions deep = test::binary();
  deep.morton_bits = MortonBits::Bits63;
  deep.max_leaf_size = 1;
  const Mesh chain = geometric_series(4, 1);  // 62 levels
  expect_hash_finds_every_node(ctx, build(ctx, chain, deep), chain, "geometric series");
}

// A failed attempt starts again from the buckets with the next bucket seed (here forced: none
// fails for real); the hash is then just as complete. After 8 failures the tree falls back to
// the stack kernel, with the same answers.
TEST(PerfectHash, FailedAttemptsRetryThenFallBack) {
  Context& ctx = test::test_context();
  const Case& c = scene_case("closed_room");
  for (const std::uint32_t failures : {1u, 3u, 8u}) {
    Bvh bvh = build(ctx, c.mesh, test::binary());
    detail::build_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()), bvh.impl(),
                                 {.failed_attempts = failures});
    const std::string what = std::to_string(failures) + " failed attempts";
    EXPECT_EQ(bvh.stats().stackless.fallback, failures >= 8) << what;
    if (failures < 8) {
      EXPECT_EQ(bvh.impl().binary()->hash.bucket_seed, failures) << what;
      expect_hash_finds_every_node(ctx, bvh, c.mesh, what);
    } else {
      EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u);
    }
    const std::span<const Ray> rays = std::span<const Ray>(c.rays).first(4000);
    const std::vector<Hit> expected(c.expected.begin(), c.expected.begin() + 4000);
    expect_stackless_matches_stack(ctx, bvh, c.mesh, rays, expected, what);
  }
}

// `figure` of the hash `bvh` gets under each of the first 8 bucket seeds (the attempts before
// it forced to fail).
template <class Figure>
std::vector<std::uint32_t> per_bucket_seed(Context& ctx, Bvh& bvh, Figure figure) {
  std::vector<std::uint32_t> figures;
  for (std::uint32_t seed = 0; seed < 8; ++seed) {
    detail::build_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()), bvh.impl(),
                                 {.failed_attempts = seed});
    EXPECT_FALSE(bvh.stats().stackless.fallback) << seed;
    EXPECT_EQ(bvh.impl().binary()->hash.bucket_seed, seed);
    figures.push_back(figure());
  }
  return figures;
}

// The seeds are searched into a scratch table sized from the node count, before the host knows
// the table's size (one read per attempt). A table above that capacity fails the attempt on
// the device (no bucket writes past it); the next bucket seed whose table fits is taken, and
// with none the tree falls back to the stack kernel. Here the capacity is forced below the
// table of bucket seed 0.
TEST(PerfectHash, TableAboveTheScratchCapacityRetriesThenFallsBack) {
  Context& ctx = test::test_context();
  const Case& c = scene_case("closed_room");
  Bvh bvh = build(ctx, c.mesh, test::binary());
  const std::vector<std::uint32_t> table_of_seed =
      per_bucket_seed(ctx, bvh, [&] { return bvh.impl().binary()->hash.table_size; });
  ASSERT_FALSE(testing::Test::HasFailure());
  const std::span<const Ray> rays = std::span<const Ray>(c.rays).first(4000);
  const std::vector<Hit> expected(c.expected.begin(), c.expected.begin() + 4000);
  // Room for fewer slots than seed 0 needs: the first seed whose table fits.
  const std::uint32_t limit = table_of_seed[0] - 1;
  ASSERT_GT(limit, 0u);
  detail::build_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()), bvh.impl(),
                               {.table_capacity = limit + 1});
  const auto fits = std::find_if(table_of_seed.begin(), table_of_seed.end(),
                                 [&](std::uint32_t t) { return t <= limit; });
  std::printf("[   NOTE   ] tables of bucket seeds 0-7: %u %u %u %u %u %u %u %u slots, limit %u\n",
              table_of_seed[0], table_of_seed[1], table_of_seed[2], table_of_seed[3],
              table_of_seed[4], table_of_seed[5], table_of_seed[6], table_of_seed[7], limit);
  EXPECT_EQ(bvh.stats().stackless.fallback, fits == table_of_seed.end());
  if (fits != table_of_seed.end()) {
    EXPECT_EQ(bvh.impl().binary()->hash.bucket_seed, fits - table_of_seed.begin());
    EXPECT_EQ(bvh.impl().binary()->hash.table_size, *fits);
    expect_hash_finds_every_node(ctx, bvh, c.mesh, "capacity below seed 0's table");
  }
  expect_stackless_matches_stack(ctx, bvh, c.mesh, rays, expected, "capacity below seed 0's table");
  // No room at all: every attempt fails (some bucket holds two keys), the stack kernel runs.
  detail::build_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()), bvh.impl(),
                               {.table_capacity = 1});
  EXPECT_TRUE(bvh.stats().stackless.fallback);
  EXPECT_EQ(bvh.stats().stackless.hash_bytes, 0u);
  expect_stackless_matches_stack(ctx, bvh, c.mesh, rays, expected, "no scratch table");
}

// The most entries any pool group needs under the hash `bvh` has: a bucket's keys beyond its
// stash of CLBVH_BK_STASH, summed over the CLBVH_BK_POOL_BUCKETS buckets of a group (the
// bucket sizes are in the heads' low byte).
std::uint32_t pool_need(Context& ctx, const Bvh& bvh) {
  const detail::BvhImpl& b = bvh.impl();
  std::vector<std::uint32_t> heads(2 * std::size_t{b.binary()->hash.buckets});
  ctx.impl().read(b.binary()->hash.heads, heads.data(), heads.size() * 4, "heads");
  std::uint32_t most = 0;
  for (std::uint32_t first = 0; first < b.binary()->hash.buckets; first += CLBVH_BK_POOL_BUCKETS) {
    std::uint32_t need = 0;
    for (std::uint32_t k = first;
         k < std::min(first + CLBVH_BK_POOL_BUCKETS, b.binary()->hash.buckets); ++k) {
      need += std::max(heads[2 * k + 1] & 0xFFu, CLBVH_BK_STASH) - CLBVH_BK_STASH;
    }
    most = std::max(most, need);
  }
  return most;
}

// A bucket's keys beyond its stash wait in the pool of its group of buckets; a pool that
// overflows fails the attempt on the device (the keys it lost are never hashed), and the next
// bucket seed whose pools suffice is taken, or with none the stack kernel. Here the pools are
// forced smaller than seed 0 needs.
TEST(PerfectHash, FullPoolRetriesThenFallsBack) {
  Context& ctx = test::test_context();
  const Case& c = scene_case("closed_room");
  Bvh bvh = build(ctx, c.mesh, test::binary());
  const std::vector<std::uint32_t> need_of_seed =
      per_bucket_seed(ctx, bvh, [&] { return pool_need(ctx, bvh); });
  ASSERT_FALSE(testing::Test::HasFailure());
  std::printf("[   NOTE   ] pool entries needed under bucket seeds 0-7: %u %u %u %u %u %u %u %u\n",
              need_of_seed[0], need_of_seed[1], need_of_seed[2], need_of_seed[3], need_of_seed[4],
              need_of_seed[5], need_of_seed[6], need_of_seed[7]);
  ASSERT_GT(need_of_seed[0], 0u) << "seed 0 needs no pool: pick a mesh with larger buckets";
  const std::span<const Ray> rays = std::span<const Ray>(c.rays).first(4000);
  const std::vector<Hit> expected(c.expected.begin(), c.expected.begin() + 4000);
  for (const std::uint32_t room : {need_of_seed[0] - 1, 0u}) {
    detail::build_stackless_hash(ctx.impl(), detail::workspace(ctx.impl()), bvh.impl(),
                                 {.pool_capacity = room + 1});
    const auto fits = std::find_if(need_of_seed.begin(), need_of_seed.end(),
                                   [&](std::uint32_t need) { return need <= room; });
    const std::string what = "pools of " + std::to_string(room) + " entries";
    EXPECT_EQ(bvh.stats().stackless.fallback, fits == need_of_seed.end()) << what;
    if (fits != need_of_seed.end()) {
      EXPECT_EQ(bvh.impl().binary()->hash.bucket_seed, fits - need_of_seed.begin()) << what;
      expect_hash_finds_every_node(ctx, bvh, c.mesh, what);
    }
    expect_stackless_matches_stack(ctx, bvh, c.mesh, rays, expected, what);
  }
}

// The same mesh gives the same hash: the seed search depends only on each bucket's key set.
TEST(PerfectHash, IsDeterministic) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::random_soup(20000, 3);
  BuildOptions eager = test::binary();
  eager.stackless.hash_at_build = true;
  const Bvh a = build(ctx, mesh, eager);
  const Bvh b = build(ctx, mesh, eager);
  ASSERT_EQ(a.impl().binary()->hash.table_size, b.impl().binary()->hash.table_size);
  ASSERT_EQ(a.impl().binary()->hash.buckets, b.impl().binary()->hash.buckets);
  auto& impl = ctx.impl();
  std::vector<std::uint32_t> ta(a.impl().binary()->hash.table_size), tb(ta.size());
  impl.read(a.impl().binary()->hash.table, ta.data(), ta.size() * 4, "table");
  impl.read(b.impl().binary()->hash.table, tb.data(), tb.size() * 4, "table");
  EXPECT_EQ(ta, tb);
  std::vector<std::uint32_t> ha(2 * std::size_t{a.impl().binary()->hash.buckets}), hb(ha.size());
  impl.read(a.impl().binary()->hash.heads, ha.data(), ha.size() * 4, "heads");
  impl.read(b.impl().binary()->hash.heads, hb.data(), hb.size() * 4, "heads");
  EXPECT_EQ(ha, hb);
}

// Build time and size on a larger mesh, printed for the record.
TEST(PerfectHash, CostIsReported) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::random_soup(200000, 5, 0.02f);
  build(ctx, mesh, test::binary());  // warm-up: kernel JIT
  for (const BuilderCase& b : kBuilders) {
    BuildOptions options = test::binary();
    options.builder = b.builder;
    options.stackless.hash_at_build = true;
    const Bvh bvh = build(ctx, mesh, options);
    const auto& s = bvh.stats();
    std::printf(
        "[   NOTE   ] %s, 200k triangles: %zu internal nodes, hash %.2f ms (build %.2f ms), "
        "%zu bytes (%.1f per node, %.1f%% of the BVH), %u buckets, %u slots\n",
        b.name, s.nodes, s.stackless.hash_ms, s.build_ms, s.stackless.hash_bytes,
        double(s.stackless.hash_bytes) / double(s.nodes),
        100.0 * double(s.stackless.hash_bytes) / double(s.bytes), bvh.impl().binary()->hash.buckets,
        bvh.impl().binary()->hash.table_size);
    EXPECT_GT(s.stackless.hash_ms, 0.0);
    EXPECT_LE(s.stackless.hash_bytes, 12 * s.nodes + 64);
    EXPECT_LE(bvh.impl().binary()->hash.table_size, s.nodes + 64);
  }
}

// --- The key / trail arithmetic on the CPU ---------------------------------------------------
//
// A tree with a "ray": every child has an entry distance at least its parent's, a random
// "missed" flag, and each leaf a hit distance at least its entry. Both walkers follow the
// kernels' rules: test both children against the closest hit t (hit iff not missed and
// entry <= t), take hit leaves at once (t = min(t, hit)), enter the nearer of the internal
// children still within t (child 0 on a tie). The stack walker pushes the other one and pops
// without a test; the key/trail walker postpones it in the trail and backtracks with ctz,
// enters the cached deepest postponed node, or else looks its parent up by key in a map (the
// hash's job) and re-tests its entry against t.

struct CpuTree {
  // child[i][side]: an internal node index, or ~leaf for a leaf.
  std::vector<std::array<std::int64_t, 2>> child;
  std::size_t leaves = 0;
};

bool is_leaf(std::int64_t c) { return c < 0; }

struct CpuRay {
  std::vector<std::array<std::uint32_t, 2>> entry;  // per internal node and side
  std::vector<std::array<bool, 2>> missed;
  std::vector<std::uint32_t> leaf_hit;  // per leaf
};

CpuRay random_ray(const CpuTree& tree, detail::Pcg32& rng) {
  CpuRay ray;
  ray.entry.resize(tree.child.size());
  ray.missed.resize(tree.child.size());
  ray.leaf_hit.resize(tree.leaves);
  const std::uint32_t miss_per_256 = rng.next_u32() % 64;
  // Top-down so that entries grow with depth: parents come before children in `order`.
  std::vector<std::pair<std::uint32_t, std::uint32_t>> todo = {{0, 0}};  // node, its entry
  while (!todo.empty()) {
    const auto [node, base] = todo.back();
    todo.pop_back();
    for (int side = 0; side < 2; ++side) {
      const std::uint32_t e = base + rng.next_u32() % 4;
      ray.entry[node][side] = e;
      ray.missed[node][side] = (rng.next_u32() & 255u) < miss_per_256;
      const std::int64_t c = tree.child[node][side];
      if (is_leaf(c)) {
        ray.leaf_hit[static_cast<std::size_t>(~c)] = e + rng.next_u32() % 8;
      } else {
        todo.push_back({static_cast<std::uint32_t>(c), e});
      }
    }
  }
  return ray;
}

struct Walk {
  std::vector<std::size_t> leaves;    // leaves whose hit was taken, in order
  std::vector<std::uint32_t> visits;  // internal nodes visited (stack: those worth a visit)
  std::uint32_t t = 0;
  std::size_t fruitless = 0;   // stack: popped nodes beyond t, visited for nothing
  bool claim_broken = false;   // stack: such a visit took a leaf or entered a child
  std::size_t cache_hits = 0;  // key/trail: backtracking steps served by `pending`
  bool cache_wrong = false;    // key/trail: `pending` was not the target node
};

// One visit: tests both children, takes hit leaves, and says which internal children to enter
// (go); `done` when an any-hit query has its hit.
void visit(const CpuTree& tree, const CpuRay& ray, std::uint32_t node, bool any, Walk& w,
           bool& done, bool go[2]) {
  w.visits.push_back(node);
  bool hit[2];
  for (int side = 0; side < 2; ++side) {
    hit[side] = !ray.missed[node][side] && ray.entry[node][side] <= w.t;
  }
  for (int side = 0; side < 2; ++side) {
    const std::int64_t c = tree.child[node][side];
    if (!hit[side] || !is_leaf(c)) continue;
    const auto leaf = static_cast<std::size_t>(~c);
    if (ray.leaf_hit[leaf] <= w.t) {
      w.t = ray.leaf_hit[leaf];
      w.leaves.push_back(leaf);
      if (any) {
        done = true;
        return;
      }
    }
  }
  for (int side = 0; side < 2; ++side) {
    go[side] = hit[side] && !is_leaf(tree.child[node][side]) && ray.entry[node][side] <= w.t;
  }
}

// The stack walker of trace/stack.cl: a popped node is visited without a test. When its
// entry is already beyond t that visit must do nothing (all its children lie beyond t too);
// it is checked, counted and left out of `visits`, which then must equal the key/trail
// walker's.
Walk stack_walk(const CpuTree& tree, const CpuRay& ray, std::uint32_t tmax, bool any) {
  Walk w;
  w.t = tmax;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> stack;  // node, its entry
  std::uint32_t node = 0;
  bool beyond = false;  // the node was popped with its entry beyond t
  for (;;) {
    const std::size_t taken = w.leaves.size();
    bool done = false;
    bool go[2] = {false, false};
    visit(tree, ray, node, any, w, done, go);
    if (beyond) {
      w.claim_broken |= done || go[0] || go[1] || w.leaves.size() != taken;
      w.visits.pop_back();
      ++w.fruitless;
    }
    if (done) return w;
    const auto ref = [&](int side) { return static_cast<std::uint32_t>(tree.child[node][side]); };
    if (go[0] && go[1]) {
      const bool near0 = ray.entry[node][0] <= ray.entry[node][1];
      stack.push_back({ref(near0 ? 1 : 0), ray.entry[node][near0 ? 1 : 0]});
      node = ref(near0 ? 0 : 1);
      beyond = false;
    } else if (go[0] || go[1]) {
      node = ref(go[0] ? 0 : 1);
      beyond = false;
    } else {
      if (stack.empty()) return w;
      node = stack.back().first;
      beyond = stack.back().second > w.t;
      stack.pop_back();
    }
  }
}

// The key/trail walker of trace/stackless.cl, with its one-entry cache `pending` of the deepest
// postponed node itself (set at a postponement, dropped when a closest-hit query's t shrinks),
// which backtracking enters without a lookup or a re-test. Each use of the cache is checked
// against the map; an any-hit query backtracks without the re-test (its t never shrinks), and
// `visits` equal to the stack walker's useful ones shows that neither skipped test mattered.
Walk key_trail_walk(const CpuTree& tree, const CpuRay& ray, std::uint32_t tmax, bool any,
                    const std::unordered_map<std::uint64_t, std::uint32_t>& node_of_key) {
  constexpr std::uint32_t kNone = 0xFFFFFFFFu;
  Walk w;
  w.t = tmax;
  std::uint32_t node = 0;
  std::uint64_t key = 1;
  std::uint64_t trail = 0;
  std::uint32_t pending = kNone;
  // ctz as the OpenCL C 1.2 build computes it (common.h): popcount((x & -x) - 1).
  const auto ctz = [](std::uint64_t x) { return std::popcount((x & (0 - x)) - 1); };
  for (;;) {
    bool done = false;
    bool go[2] = {false, false};
    const std::uint32_t t_before = w.t;
    visit(tree, ray, node, any, w, done, go);
    if (done) return w;
    if (w.t != t_before) pending = kNone;  // a nearer hit: the cached node may be missed now
    if (go[0] || go[1]) {
      const bool first1 = go[0] && go[1] ? ray.entry[node][1] < ray.entry[node][0] : go[1];
      key = (key << 1) | (first1 ? 1u : 0u);
      trail = (trail << 1) | (go[0] && go[1] ? 1u : 0u);
      if (go[0] && go[1]) pending = static_cast<std::uint32_t>(tree.child[node][first1 ? 0 : 1]);
      node = static_cast<std::uint32_t>(tree.child[node][first1 ? 1 : 0]);
      continue;
    }
    bool entered = false;
    while (trail != 0 && !entered) {
      const int up = ctz(trail);
      trail = (trail >> up) ^ 1u;
      key = (key >> up) ^ 1u;
      const std::uint32_t parent = node_of_key.at(key >> 1);
      const auto side = static_cast<int>(key & 1u);
      const auto target = static_cast<std::uint32_t>(tree.child[parent][side]);
      if (pending != kNone) {  // entered as it is: no lookup, no re-test
        w.cache_wrong |= pending != target;
        ++w.cache_hits;
        node = pending;
        pending = kNone;
        entered = true;
      } else if (any || ray.entry[parent][side] <= w.t) {  // the re-test against the current t
        node = target;
        entered = true;
      }
    }
    if (!entered) return w;
  }
}

// Keys by a plain recursive definition, and the tree's internal depth (levels).
std::unordered_map<std::uint64_t, std::uint32_t> keys_of(const CpuTree& tree, std::size_t* depth) {
  std::unordered_map<std::uint64_t, std::uint32_t> map;
  *depth = 0;
  std::function<void(std::uint32_t, std::uint64_t, std::size_t)> walk =
      [&](std::uint32_t node, std::uint64_t key, std::size_t level) {
        map.emplace(key, node);
        *depth = std::max(*depth, level + 1);
        for (int side = 0; side < 2; ++side) {
          const std::int64_t c = tree.child[node][side];
          if (!is_leaf(c)) walk(static_cast<std::uint32_t>(c), key * 2 + side, level + 1);
        }
      };
  walk(0, 1, 0);
  return map;
}

// Backtracking steps the key/trail walker served from its cache, over the whole test run.
std::size_t g_cache_hits = 0;

// Runs both walkers on `rays_per_tree` random rays (closest and any hit) and compares. Returns
// how many postponed nodes were beyond t when backtracking reached them (the re-test's case).
std::size_t walkers_agree(const CpuTree& tree, std::uint32_t seed, int rays_per_tree,
                          const std::string& what) {
  std::size_t fruitless = 0;
  std::size_t depth = 0;
  const auto map = keys_of(tree, &depth);
  EXPECT_EQ(map.size(), tree.child.size()) << what << ": keys are not distinct";
  EXPECT_LE(depth, 64u) << what;
  if (map.size() != tree.child.size() || depth > 64) return fruitless;
  detail::Pcg32 rng(seed);
  for (int r = 0; r < rays_per_tree; ++r) {
    const CpuRay ray = random_ray(tree, rng);
    const std::uint32_t tmax = r % 3 == 0 ? 1000000u : rng.next_u32() % 64;
    for (const bool any : {false, true}) {
      const Walk a = stack_walk(tree, ray, tmax, any);
      const Walk b = key_trail_walk(tree, ray, tmax, any, map);
      const bool same =
          !a.claim_broken && !b.cache_wrong && a.leaves == b.leaves && a.visits == b.visits;
      EXPECT_FALSE(a.claim_broken) << what << ", ray " << r << ", any " << any;
      EXPECT_FALSE(b.cache_wrong) << what << ", ray " << r << ", any " << any;
      EXPECT_EQ(a.leaves, b.leaves) << what << ", ray " << r << ", any " << any;
      EXPECT_EQ(a.visits, b.visits) << what << ", ray " << r << ", any " << any;
      if (!same) return fruitless;
      EXPECT_EQ(a.t, b.t) << what << ", ray " << r;
      fruitless += a.fruitless;
      g_cache_hits += b.cache_hits;
    }
  }
  return fruitless;
}

// walkers_agree as a statement (its assertions return early).
#define EXPECT_WALKERS_AGREE(tree, seed, rays, what, fruitless)   \
  do {                                                            \
    (fruitless) += walkers_agree((tree), (seed), (rays), (what)); \
    if (::testing::Test::HasFatalFailure()) return;               \
  } while (false)

// Every tree shape with `leaves` leaves, as preorder codes ('I' internal, 'L' leaf).
const std::vector<std::string>& shapes_of(std::size_t leaves) {
  static std::map<std::size_t, std::vector<std::string>> memo;
  if (auto it = memo.find(leaves); it != memo.end()) return it->second;
  std::vector<std::string> out;
  if (leaves == 1) {
    out.push_back("L");
  } else {
    for (std::size_t left = 1; left < leaves; ++left) {
      for (const std::string& l : shapes_of(left)) {
        for (const std::string& r : shapes_of(leaves - left)) out.push_back("I" + l + r);
      }
    }
  }
  return memo.emplace(leaves, std::move(out)).first->second;
}

// The tree of a preorder code; internal nodes numbered in preorder (root 0).
CpuTree tree_of(const std::string& code) {
  CpuTree tree;
  std::size_t at = 0;
  std::function<std::int64_t()> make = [&]() -> std::int64_t {
    if (code[at++] == 'L') return ~static_cast<std::int64_t>(tree.leaves++);
    const auto index = tree.child.size();
    tree.child.push_back({0, 0});
    const std::int64_t l = make();
    const std::int64_t r = make();
    tree.child[index] = {l, r};
    return static_cast<std::int64_t>(index);
  };
  make();
  return tree;
}

TEST(BkKeys, AllSmallTreesMatchTheStackWalker) {
  std::size_t shapes = 0, fruitless = 0;
  const std::size_t catalan[] = {1, 1, 2, 5, 14, 42, 132, 429, 1430};  // C(leaves - 1)
  for (std::size_t leaves = 2; leaves <= 9; ++leaves) {
    const auto& codes = shapes_of(leaves);
    EXPECT_EQ(codes.size(), catalan[leaves - 1]) << leaves << " leaves";
    for (const std::string& code : codes) {
      EXPECT_WALKERS_AGREE(tree_of(code), static_cast<std::uint32_t>(shapes++), 12, "shape " + code,
                           fruitless);
    }
  }
  EXPECT_EQ(shapes, 2055u);
  EXPECT_GT(fruitless, 0u) << "no postponed node was ever culled at backtracking";
}

// A random tree of `leaves` leaves whose internal depth stays within `max_depth`: each split is
// uniform, very skewed or balanced, as the random generator picks.
CpuTree random_tree(std::size_t leaves, std::size_t max_depth, detail::Pcg32& rng) {
  CpuTree tree;
  std::function<std::int64_t(std::size_t, std::size_t)> make = [&](std::size_t n,
                                                                   std::size_t level) {
    if (n == 1) return ~static_cast<std::int64_t>(tree.leaves++);
    const auto index = static_cast<std::int64_t>(tree.child.size());
    tree.child.push_back({0, 0});
    // Below this node there are max_depth - level - 1 internal levels for each side.
    const std::size_t room = max_depth - level - 1;
    const std::size_t cap = room >= 63 ? n : std::min<std::size_t>(n - 1, std::size_t{1} << room);
    const std::size_t lo = n - std::min(n - 1, cap);  // the right side must fit too
    std::size_t left = 0;
    switch (rng.next_u32() % 3) {
      case 0:
        left = 1 + rng.next_u32() % (n - 1);
        break;
      case 1:
        left = rng.next_u32() % 2 == 0 ? 1 : n - 1;
        break;
      default:
        left = n / 2;
        break;
    }
    left = std::clamp(left, lo, cap);
    const std::int64_t l = make(left, level + 1);
    const std::int64_t r = make(n - left, level + 1);
    tree.child[static_cast<std::size_t>(index)] = {l, r};
    return index;
  };
  make(leaves, 0);
  return tree;
}

TEST(BkKeys, RandomTreesMatchTheStackWalker) {
  detail::Pcg32 rng(77);
  std::size_t fruitless = 0;
  for (int k = 0; k < 300; ++k) {
    // Sizes log-uniform in [2, 4096].
    const auto leaves = static_cast<std::size_t>(std::exp2(1.0 + 11.0 * rng.next_float()));
    const std::size_t n = std::max<std::size_t>(2, leaves);
    // Room for the tree: 8 .. 63 levels, at least the balanced tree's.
    const auto balanced = static_cast<std::size_t>(std::bit_width(n - 1));
    const std::size_t max_depth = std::max<std::size_t>(balanced, 8 + rng.next_u32() % 56);
    const CpuTree tree = random_tree(n, max_depth, rng);
    EXPECT_WALKERS_AGREE(
        tree, 1000u + static_cast<std::uint32_t>(k), n > 1000 ? 4 : 16,
        "random tree " + std::to_string(k) + " of " + std::to_string(n) + " leaves", fruitless);
  }
  EXPECT_GT(fruitless, 0u);
  EXPECT_GT(g_cache_hits, 0u) << "the cached postponed node was never used";
}

// Chains: every internal node has one leaf child and one internal child, on the left, on the
// right, or alternating, 1 to 64 levels (64: keys of all 64 bits; the library stops at 63).
TEST(BkKeys, OneSidedChainsUpToTheDepthLimit) {
  std::size_t fruitless = 0;
  for (std::size_t levels = 1; levels <= 64; ++levels) {
    for (int pattern = 0; pattern < 3; ++pattern) {
      CpuTree tree;
      for (std::size_t i = 0; i < levels; ++i) {
        const int inner_side = pattern == 0 ? 0 : pattern == 1 ? 1 : static_cast<int>(i % 2);
        std::array<std::int64_t, 2> c;
        c[static_cast<std::size_t>(1 - inner_side)] = ~static_cast<std::int64_t>(tree.leaves++);
        c[static_cast<std::size_t>(inner_side)] = i + 1 < levels
                                                      ? static_cast<std::int64_t>(i + 1)
                                                      : ~static_cast<std::int64_t>(tree.leaves++);
        tree.child.push_back(c);
      }
      std::size_t depth = 0;
      keys_of(tree, &depth);
      ASSERT_EQ(depth, levels);
      EXPECT_WALKERS_AGREE(
          tree, static_cast<std::uint32_t>(levels * 3 + pattern), 40,
          "chain of " + std::to_string(levels) + " levels, pattern " + std::to_string(pattern),
          fruitless);
    }
  }
}

// The ctz form the OpenCL C 1.2 build uses (common.h), against std::countr_zero.
TEST(BkKeys, PopcountCtzMatchesCountrZero) {
  detail::Pcg32 rng(5);
  std::vector<std::uint64_t> values = {0,          1,          2,     3,
                                       1ull << 62, 1ull << 63, ~0ull, 0x8000000000000001ull};
  for (int i = 0; i < 10000; ++i) {
    const std::uint64_t x = (std::uint64_t{rng.next_u32()} << 32) | rng.next_u32();
    values.push_back(x << (rng.next_u32() % 64));
  }
  for (const std::uint64_t x : values) {
    EXPECT_EQ(std::popcount((x & (0 - x)) - 1), std::countr_zero(x)) << x;
  }
}

}  // namespace
}  // namespace clbvh
