// The HLBVH builder: tree invariants (the validator of every builder), traces that agree with
// the brute-force oracle ray for ray, a lower SAH cost than Apetrei where triangle sizes vary
// widely, and the cluster cases that break top-level builders.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <glm/common.hpp>
#include <optional>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "lib/build.hpp"
#include "lib/oracle.hpp"
#include "lib/random.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/tree_check.hpp"

namespace clbvh {
namespace {

using test::test_context;

// The binary trees (width 2): these tests check the HLBVH clusters and top tree, and the figures
// of the binary tree; the wide collapse of it is tested in wide_build_test.cpp.
BuildOptions hlbvh(unsigned cluster_bits = 15, unsigned max_leaf = 4,
                   MortonBits bits = MortonBits::Auto, std::size_t local = 0) {
  BuildOptions o = test::binary();
  o.builder = Builder::Hlbvh;
  o.hlbvh.cluster_bits = cluster_bits;
  o.max_leaf_size = max_leaf;
  o.morton_bits = bits;
  o.local_size = local;
  return o;
}

// Exactly cluster_bits (no growth by cluster_bits_max): the tests name the grid they mean.
BuildOptions hlbvh_sah(unsigned cluster_bits = 15, unsigned max_leaf = 4,
                       MortonBits bits = MortonBits::Auto, std::size_t local = 0) {
  BuildOptions o = hlbvh(cluster_bits, max_leaf, bits, local);
  o.hlbvh.cluster_sah = true;
  o.hlbvh.cluster_bits_max = cluster_bits;
  return o;
}

BuildOptions apetrei(unsigned max_leaf = 4, MortonBits bits = MortonBits::Auto) {
  BuildOptions o = test::binary();
  o.builder = Builder::Apetrei;
  o.max_leaf_size = max_leaf;
  o.morton_bits = bits;
  return o;
}

// The validator with exact boxes, and the figures Stats reports against what it walked.
void expect_sound(const Mesh& mesh, const Bvh& bvh) {
  const auto tree = test::download(test_context(), bvh);
  test::TreeFigures f;
  ASSERT_EQ(test::check_tree(mesh, tree, true, &f), "");
  EXPECT_EQ(bvh.stats().nodes, f.inner);
  EXPECT_EQ(bvh.stats().leaves, f.leaves);
  EXPECT_EQ(bvh.stats().depth, f.depth);
  EXPECT_LE(f.max_leaf, std::max<std::size_t>(1, bvh.impl().max_leaf_size));
  EXPECT_GE(bvh.stats().depth, bvh.stats().hlbvh.top_depth);
}

// Rays from random points in the scene box, widened by 30% on each side, towards random
// points of `target` (the scene box when empty).
std::vector<Ray> random_rays(const Mesh& mesh, std::size_t count, std::uint32_t seed,
                             Aabb target = {}) {
  Aabb box;
  for (const auto& v : mesh.vertices) {
    box.lower = glm::min(box.lower, v);
    box.upper = glm::max(box.upper, v);
  }
  if (target.empty()) target = box;
  detail::Pcg32 rng(seed);
  auto point = [&](const Aabb& b, float margin) {
    const glm::vec3 size = b.upper - b.lower;
    return b.lower - margin * size +
           (1.0f + 2.0f * margin) * size *
               glm::vec3(rng.next_float(), rng.next_float(), rng.next_float());
  };
  std::vector<Ray> rays;
  rays.reserve(count);
  for (std::size_t i = 0; i < count; ++i) {
    const glm::vec3 origin = point(box, 0.3f);
    rays.push_back({origin, 0.0f, point(target, 0.0f) - origin, INFINITY});
  }
  return rays;
}

// Half the rays at the scene, half at the small object at the origin of
// dense_object_in_room (radius 0.01). The tests keep the room at half-size 4: from farther
// away the oracle itself reports false hits on the object's tiny triangles (at a vertex,
// u = v = 0, where the plane is not even near; e.g. room 10, seed 4, ray 4529, triangle 3924),
// which a BVH's box test rightly culls.
std::vector<Ray> room_and_object_rays(const Mesh& mesh, std::size_t count, std::uint32_t seed) {
  std::vector<Ray> rays = random_rays(mesh, count / 2, seed);
  const Aabb object{glm::vec3(-0.01f), glm::vec3(0.01f)};
  const std::vector<Ray> aimed = random_rays(mesh, count - count / 2, seed + 1, object);
  rays.insert(rays.end(), aimed.begin(), aimed.end());
  return rays;
}

// trace and occluded agree with the oracle on every ray: the same triangle at the same t,
// bit for bit (traversal and oracle do the same float operations).
void expect_oracle_agreement(const Mesh& mesh, const Bvh& bvh, const std::vector<Ray>& rays,
                             double min_hit_fraction = 0.1) {
  const auto hits = trace(test_context(), bvh, rays);
  const auto any = occluded(test_context(), bvh, rays);
  const auto want = ref::trace_brute(mesh, rays);
  std::size_t hit_count = 0;
  for (std::size_t i = 0; i < rays.size(); ++i) {
    ASSERT_EQ(hits[i].prim, want[i].prim) << "ray " << i;
    ASSERT_EQ(hits[i].t, want[i].t) << "ray " << i;
    ASSERT_EQ(any[i], want[i].prim != kMiss ? 1 : 0) << "ray " << i;
    hit_count += want[i].prim != kMiss;
  }
  EXPECT_GE(static_cast<double>(hit_count), min_hit_fraction * static_cast<double>(rays.size()))
      << "too few hits to test anything";
}

// n triangles with distinct centroids (so distinct Morton cells) whose boxes are all the cube
// [-1, 1]^3: every cluster has the same box centre, so no SAH plane separates them anywhere
// in the top tree and every split is the object-median fallback.
Mesh equal_box_centres(std::size_t n) {
  Mesh m;
  for (std::size_t i = 0; i < n; ++i) {
    const float t = -0.9f + 1.8f * static_cast<float>(i) / static_cast<float>(n);
    const auto base = static_cast<unsigned>(m.vertices.size());
    m.vertices.insert(m.vertices.end(), {{-1, -1, -1}, {1, 1, 1}, {t, t, t}});
    m.triangles.push_back({base, base + 1, base + 2});
  }
  return m;
}

// Sets how the test context launches the HLBVH top levels (detail::HlbvhLaunch) while in
// scope: up to `top_group_max` clusters in two launches, above it one launch per level.
class TopLaunch {
 public:
  explicit TopLaunch(std::uint32_t top_group_max)
      : knob_(test_context().impl().service<detail::HlbvhLaunch>().top_group_max), old_(knob_) {
    knob_ = top_group_max;
  }
  TopLaunch(const TopLaunch&) = delete;
  TopLaunch& operator=(const TopLaunch&) = delete;
  ~TopLaunch() { knob_ = old_; }

 private:
  std::optional<std::uint32_t>& knob_;
  std::optional<std::uint32_t> old_;
};
constexpr std::uint32_t kPerLevel = 0;
constexpr std::uint32_t kTwoLaunches = 0xffffffffu;

// A chain of top-level nodes: 40 triangles centred at x = j (distinct Morton cells) whose
// boxes grow 8-fold in y and z with j, so the largest box dominates every split and the
// cheapest one peels it off alone.
Mesh growing_boxes_chain() {
  Mesh mesh;
  for (int j = 0; j < 40; ++j) {
    const float h = std::ldexp(1.0f, 3 * j);
    const float x = static_cast<float>(j);
    const auto base = static_cast<unsigned>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(),
                         {{x - 0.5f, -h, -h}, {x + 0.5f, h, -h}, {x, 0.0f, h}});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  return mesh;
}

TEST(Hlbvh, TreeIsSoundOnRandomSoup) {
  const Mesh mesh = scenes::random_soup(20000, 3);
  for (unsigned bits : {3u, 9u, 15u, 21u}) {
    SCOPED_TRACE("cluster_bits " + std::to_string(bits));
    const Bvh bvh = build(test_context(), mesh, hlbvh(bits));
    expect_sound(mesh, bvh);
    EXPECT_EQ(bvh.stats().builder, Builder::Hlbvh);
    EXPECT_GT(bvh.stats().hlbvh.cluster_count, 1u);
    EXPECT_GT(bvh.stats().hlbvh.top_depth, 0u);
    std::printf("soup 20k, cluster_bits %u: %zu clusters, top depth %zu, depth %zu, SAH %.3f\n",
                bits, bvh.stats().hlbvh.cluster_count, bvh.stats().hlbvh.top_depth,
                bvh.stats().depth, bvh.stats().sah_cost);
  }
}

TEST(Hlbvh, TracesAgreeWithTheOracleOnEveryRay) {
  struct Case {
    const char* name;
    Mesh mesh;
  } cases[] = {{"icosphere(4)", scenes::icosphere(4)},
               {"random_soup(8000)", scenes::random_soup(8000, 17, 0.08f)},
               {"closed_room(10)", scenes::closed_room(10)},
               {"dense_object_in_room(4)", scenes::dense_object_in_room(4, 4.0f)}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const Bvh bvh = build(test_context(), c.mesh, hlbvh(15, 4));
    expect_sound(c.mesh, bvh);
    EXPECT_GT(bvh.stats().hlbvh.cluster_count, 1u);
    expect_oracle_agreement(c.mesh, bvh, room_and_object_rays(c.mesh, 10000, 7));
  }
}

TEST(Hlbvh, TracesAgreeWithTheOracleInsideTheDemoRoom) {
  // Rays from inside a closed room: every ray hits something, many graze small objects.
  const Mesh mesh = scenes::demo();
  const Bvh bvh = build(test_context(), mesh, hlbvh());
  expect_sound(mesh, bvh);
  detail::Pcg32 rng(3);
  std::vector<Ray> rays;
  for (int i = 0; i < 10000; ++i) {
    const glm::vec3 o(1.8f * rng.next_float() - 0.9f, 1.8f * rng.next_float() - 0.9f,
                      1.8f * rng.next_float() - 0.9f);
    const glm::vec3 d(rng.next_float() - 0.5f, rng.next_float() - 0.5f, rng.next_float() - 0.5f);
    rays.push_back({o, 0.0f, d, INFINITY});
  }
  expect_oracle_agreement(mesh, bvh, rays);
}

TEST(Hlbvh, SahBelowApetreiWhereTriangleSizesVary) {
  struct Case {
    const char* name;
    Mesh mesh;
  } cases[] = {{"teapot in a stadium", scenes::dense_object_in_room(5, 1000.0f)},
               {"demo room (big walls, small furniture)", scenes::demo()}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const Bvh ap = build(test_context(), c.mesh, apetrei(4));
    const Bvh hl = build(test_context(), c.mesh, hlbvh(15, 4));
    expect_sound(c.mesh, hl);
    std::printf("%s, %zu tris: SAH Apetrei %.3f, HLBVH %.3f (%zu clusters, top depth %zu)\n",
                c.name, c.mesh.triangles.size(), ap.stats().sah_cost, hl.stats().sah_cost,
                hl.stats().hlbvh.cluster_count, hl.stats().hlbvh.top_depth);
    EXPECT_LT(hl.stats().sah_cost, ap.stats().sah_cost);
  }
}

TEST(Hlbvh, ClusterBitsZeroIsExactlyTheApetreiTree) {
  const Mesh mesh = scenes::random_soup(5000, 5);
  const auto ap = test::download(test_context(), build(test_context(), mesh, apetrei(4)));
  const Bvh one = build(test_context(), mesh, hlbvh(0, 4));
  EXPECT_EQ(one.stats().hlbvh.cluster_count, 1u);
  EXPECT_EQ(one.stats().hlbvh.top_depth, 0u);
  const auto hl = test::download(test_context(), one);
  EXPECT_EQ(hl.info.root, ap.info.root);
  EXPECT_EQ(hl.info.sah_cost, ap.info.sah_cost);
  ASSERT_EQ(std::memcmp(hl.nodes.data(), ap.nodes.data(), hl.nodes.size() * sizeof(hl.nodes[0])),
            0);
}

TEST(Hlbvh, AllPrimitivesInOneCluster) {
  // A dense object far from everything else would still make clusters; equal centroids put
  // every code, hence every prefix, in one cell.
  Mesh mesh;
  for (int i = 0; i < 500; ++i) {
    const float s = 1.0f + static_cast<float>(i);
    const auto base = static_cast<unsigned>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{-s, -s, 0}, {s, -s, 0}, {0, 2 * s, 0}});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  for (unsigned bits : {15u, 30u, 63u}) {
    const Bvh bvh = build(test_context(), mesh, hlbvh(bits, 4));
    EXPECT_EQ(bvh.stats().hlbvh.cluster_count, 1u);
    EXPECT_EQ(bvh.stats().hlbvh.top_depth, 0u);
    expect_sound(mesh, bvh);
  }
}

TEST(Hlbvh, EveryPrimitiveItsOwnCluster) {
  // Prefixes as long as the codes: clusters are runs of equal codes, here single primitives.
  const Mesh mesh = scenes::random_soup(3000, 8, 0.05f);
  for (const auto& [bits, width] :
       {std::pair{30u, MortonBits::Bits30}, std::pair{63u, MortonBits::Bits63}}) {
    SCOPED_TRACE("code bits " + std::to_string(bits));
    const Bvh bvh = build(test_context(), mesh, hlbvh(bits, 4, width));
    EXPECT_EQ(bvh.stats().hlbvh.cluster_count,
              mesh.triangles.size() - bvh.stats().duplicate_codes * (bits == 30 ? 1 : 0));
    expect_sound(mesh, bvh);
    EXPECT_EQ(bvh.stats().leaves, mesh.triangles.size()) << "a top level never collapses";
    expect_oracle_agreement(mesh, bvh, random_rays(mesh, 10000, 9));
  }
}

TEST(Hlbvh, AllClusterCentresEqualSplitAtTheMedian) {
  const Mesh mesh = equal_box_centres(1024);
  const Bvh bvh = build(test_context(), mesh, hlbvh(30, 1, MortonBits::Bits30));
  EXPECT_EQ(bvh.stats().hlbvh.cluster_count, 1024u);
  expect_sound(mesh, bvh);
  // Median splits of 1024 clusters: a perfect tree of 10 levels, no chain.
  EXPECT_EQ(bvh.stats().hlbvh.top_depth, 10u);
  EXPECT_EQ(bvh.stats().depth, 10u);
}

TEST(Hlbvh, DeepTopLevelChainTakesSeveralBatchesOfLevels) {
  // One launch per level: the chain is far deeper than the first batch of levels the host
  // enqueues (bit_width(40) + 1) before it reads the task counts.
  const Mesh mesh = growing_boxes_chain();
  const TopLaunch per_level(kPerLevel);
  const Bvh bvh = build(test_context(), mesh, hlbvh(63, 1, MortonBits::Bits63));
  EXPECT_EQ(bvh.stats().hlbvh.cluster_count, 40u);
  EXPECT_GT(bvh.stats().hlbvh.top_depth, 30u);
  expect_sound(mesh, bvh);
}

// The top levels in two launches (hlbvh_top_group's levels, then hlbvh_top_subtrees' walks)
// and in one launch per level (hlbvh_split) make the same tree, bit for bit, at every
// work-group size, plain and with cluster_sah: on scenes of many clusters, a deep chain, all
// cluster centres equal (median splits everywhere) and two clusters.
TEST(Hlbvh, TopLevelsInTwoLaunchesAreTheTreeOfOneLaunchPerLevel) {
  struct Case {
    const char* name;
    Mesh mesh;
    BuildOptions options;
  };
  Mesh two{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {10, 10, 10}, {11, 10, 10}, {10, 11, 10}},
           {{0, 1, 2}, {3, 4, 5}}};
  const Case cases[] = {
      {"soup", scenes::random_soup(30001, 11), hlbvh(15, 4)},
      {"soup, cluster_sah", scenes::random_soup(30001, 11), hlbvh_sah(14, 4)},
      {"object in a room, cluster_sah", scenes::dense_object_in_room(4, 4.0f), hlbvh_sah(9, 4)},
      {"chain", growing_boxes_chain(), hlbvh(63, 1, MortonBits::Bits63)},
      {"chain, cluster_sah", growing_boxes_chain(), hlbvh_sah(63, 1, MortonBits::Bits63)},
      {"equal centres", equal_box_centres(1024), hlbvh(30, 1, MortonBits::Bits30)},
      {"two", two, hlbvh(30, 1)},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    test::HostTree reference;
    std::size_t top_depth = 0;
    {
      const TopLaunch per_level(kPerLevel);
      const Bvh bvh = build(test_context(), c.mesh, c.options);
      reference = test::download(test_context(), bvh);
      top_depth = bvh.stats().hlbvh.top_depth;
    }
    ASSERT_EQ(test::check_tree(c.mesh, reference, true), "");
    for (std::size_t local : {0u, 1u, 3u, 64u}) {
      SCOPED_TRACE("local " + std::to_string(local));
      const TopLaunch two_launches(kTwoLaunches);
      BuildOptions o = c.options;
      o.local_size = local;
      const Bvh bvh = build(test_context(), c.mesh, o);
      const auto tree = test::download(test_context(), bvh);
      ASSERT_EQ(tree.info.root, reference.info.root);
      ASSERT_EQ(tree.order, reference.order);
      ASSERT_EQ(tree.nodes.size(), reference.nodes.size());
      ASSERT_EQ(std::memcmp(tree.nodes.data(), reference.nodes.data(),
                            tree.nodes.size() * sizeof(detail::BvhNode)),
                0);
      EXPECT_EQ(tree.info.sah_cost, reference.info.sah_cost);
      EXPECT_EQ(bvh.stats().hlbvh.top_depth, top_depth);
    }
  }
}

TEST(Hlbvh, TinyMeshes) {
  const Bvh empty = build(test_context(), Mesh{}, hlbvh());
  EXPECT_EQ(empty.stats().leaves, 0u);
  EXPECT_EQ(empty.stats().hlbvh.cluster_count, 0u);
  EXPECT_EQ(empty.impl().info.root, CLBVH_INVALID);

  Mesh one{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}};
  const Bvh b1 = build(test_context(), one, hlbvh(30));
  EXPECT_EQ(b1.stats().leaves, 1u);
  EXPECT_EQ(b1.stats().hlbvh.cluster_count, 1u);
  expect_sound(one, b1);

  // Two triangles far apart: two clusters under one top-level node.
  Mesh two{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {10, 10, 10}, {11, 10, 10}, {10, 11, 10}},
           {{0, 1, 2}, {3, 4, 5}}};
  const Bvh b2 = build(test_context(), two, hlbvh(30, 1));
  EXPECT_EQ(b2.stats().hlbvh.cluster_count, 2u);
  EXPECT_EQ(b2.stats().hlbvh.top_depth, 1u);
  EXPECT_EQ(b2.stats().nodes, 1u);
  EXPECT_EQ(b2.stats().leaves, 2u);
  expect_sound(two, b2);
  expect_oracle_agreement(two, b2, random_rays(two, 2000, 1), 0.001);

  // Three: a pair below the root.
  Mesh three = two;
  three.vertices.insert(three.vertices.end(), {{-10, 0, 0}, {-9, 0, 0}, {-10, 1, 0}});
  three.triangles.push_back({6, 7, 8});
  const Bvh b3 = build(test_context(), three, hlbvh(30, 1));
  EXPECT_EQ(b3.stats().hlbvh.cluster_count, 3u);
  EXPECT_EQ(b3.stats().hlbvh.top_depth, 2u);
  expect_sound(three, b3);
}

TEST(Hlbvh, ThirtyAndSixtyThreeBitCodes) {
  const Mesh mesh = scenes::dense_object_in_room(4, 4.0f);
  for (MortonBits bits : {MortonBits::Bits30, MortonBits::Bits63}) {
    const Bvh bvh = build(test_context(), mesh, hlbvh(15, 4, bits));
    EXPECT_EQ(bvh.stats().morton_bits, bits == MortonBits::Bits30 ? 30u : 63u);
    EXPECT_GT(bvh.stats().hlbvh.cluster_count, 1u);
    expect_sound(mesh, bvh);
    expect_oracle_agreement(mesh, bvh, room_and_object_rays(mesh, 10000, 4));
  }
}

TEST(Hlbvh, SeveralLocalSizesGiveTheSameTree) {
  // The cluster subtrees and the bottom-up finish meet siblings across work-groups; on PoCL
  // that only interleaves at tiny local sizes.
  const Mesh mesh = scenes::random_soup(30001, 11);
  const auto reference = test::download(test_context(), build(test_context(), mesh, hlbvh()));
  for (std::size_t local : {1u, 2u, 4u, 64u}) {
    SCOPED_TRACE("local " + std::to_string(local));
    const Bvh bvh = build(test_context(), mesh, hlbvh(15, 4, MortonBits::Auto, local));
    const auto tree = test::download(test_context(), bvh);
    ASSERT_EQ(test::check_tree(mesh, tree, true), "");
    ASSERT_EQ(tree.info.root, reference.info.root);
    ASSERT_EQ(std::memcmp(tree.nodes.data(), reference.nodes.data(),
                          tree.nodes.size() * sizeof(detail::BvhNode)),
              0);
    EXPECT_EQ(tree.info.sah_cost, reference.info.sah_cost);
  }
}

TEST(Hlbvh, TopBinsChangeTheTreeNotItsSoundness) {
  const Mesh mesh = scenes::demo();
  for (unsigned bins : {2u, 8u, 32u}) {
    BuildOptions o = hlbvh();
    o.hlbvh.top_bins = bins;
    const Bvh bvh = build(test_context(), mesh, o);
    expect_sound(mesh, bvh);
    std::printf("demo, top_bins %u: SAH %.3f\n", bins, bvh.stats().sah_cost);
  }
  BuildOptions bad = hlbvh();
  bad.hlbvh.top_bins = 1;
  EXPECT_THROW(build(test_context(), mesh, bad), Error);
  bad.hlbvh.top_bins = 33;
  EXPECT_THROW(build(test_context(), mesh, bad), Error);
}

TEST(Hlbvh, RefitKeepsTheTopologyAndAgreesWithTheOracle) {
  Mesh mesh = scenes::random_soup(4000, 23, 0.08f);
  Bvh bvh = build(test_context(), mesh, hlbvh(12, 4));
  ASSERT_GT(bvh.stats().hlbvh.cluster_count, 1u);
  const auto before = test::download(test_context(), bvh);
  detail::Pcg32 rng(6);
  for (auto& v : mesh.vertices) {
    v +=
        0.3f * glm::vec3(rng.next_float() - 0.5f, rng.next_float() - 0.5f, rng.next_float() - 0.5f);
  }
  refit(test_context(), bvh, mesh.vertices);
  const auto after = test::download(test_context(), bvh);
  ASSERT_EQ(test::check_tree(mesh, after, true), "");
  EXPECT_EQ(after.info.root, before.info.root);
  EXPECT_EQ(after.info.inner_nodes, before.info.inner_nodes);
  for (std::size_t i = 0; i < before.nodes.size(); ++i) {
    for (int side = 0; side < 2; ++side) {
      ASSERT_EQ(after.nodes[i].child[side].ref, before.nodes[i].child[side].ref);
      ASSERT_EQ(after.nodes[i].child[side].count, before.nodes[i].child[side].count);
    }
  }
  expect_oracle_agreement(mesh, bvh, random_rays(mesh, 10000, 2));
}

TEST(Hlbvh, StatsAreReported) {
  const Mesh mesh = scenes::random_soup(10000, 12);
  const Bvh bvh = build(test_context(), mesh, hlbvh());
  const auto& s = bvh.stats();
  EXPECT_EQ(s.builder, Builder::Hlbvh);
  EXPECT_GT(s.hlbvh.cluster_count, 1u);
  EXPECT_GT(s.hlbvh.top_depth, 0u);
  EXPECT_LE(s.hlbvh.top_depth, s.depth);
  EXPECT_GT(s.stages.top_ms, 0.0);
  EXPECT_GT(s.stages.build_ms, 0.0);
  EXPECT_GT(s.bytes, bvh.impl().binary()->nodes.capacity);
  const Bvh ap = build(test_context(), mesh, apetrei());
  EXPECT_EQ(ap.stats().hlbvh.cluster_count, 1u);
  EXPECT_EQ(ap.stats().hlbvh.top_depth, 0u);
  EXPECT_EQ(ap.stats().stages.top_ms, 0.0);
  // The duplicate count, read at once where Auto decides by it and with the last read of the
  // build where nothing does (cluster_sah keeps the 30-bit codes): the same figure.
  const Mesh crowded = scenes::dense_object_in_room(4, 4.0f);
  BuildOptions sah = hlbvh();
  sah.hlbvh.cluster_sah = true;
  const Bvh decided = build(test_context(), crowded, BuildOptions{});
  const Bvh deferred = build(test_context(), crowded, sah);
  EXPECT_GT(decided.stats().duplicate_codes, 0u);
  EXPECT_EQ(deferred.stats().duplicate_codes, decided.stats().duplicate_codes);
  EXPECT_EQ(deferred.stats().morton_bits, 30u);
}

TEST(Hlbvh, AutoPicksHlbvhWhereTheCodesCrowd) {
  // Auto's rule (BuildOptions::builder): HLBVH where detail crowds into few 30-bit cells.
  const Mesh stadium = scenes::dense_object_in_room(5, 1000.0f);
  const Bvh crowded = build(test_context(), stadium);
  EXPECT_EQ(crowded.stats().morton_bits, 63u);
  EXPECT_EQ(crowded.stats().builder, Builder::Hlbvh);
  EXPECT_GT(crowded.stats().hlbvh.cluster_count, 1u);
  expect_sound(stadium, crowded);
  const Mesh soup = scenes::random_soup(10000, 12);
  const Bvh even = build(test_context(), soup);
  EXPECT_EQ(even.stats().morton_bits, 30u);
  EXPECT_EQ(even.stats().builder, Builder::Apetrei);
  // Forced code widths: 30 bits still measure the crowding, 63 bits measure nothing.
  BuildOptions narrow;
  narrow.morton_bits = MortonBits::Bits30;
  EXPECT_EQ(build(test_context(), stadium, narrow).stats().builder, Builder::Hlbvh);
  BuildOptions wide;
  wide.morton_bits = MortonBits::Bits63;
  EXPECT_EQ(build(test_context(), stadium, wide).stats().builder, Builder::Apetrei);
  EXPECT_EQ(build(test_context(), Mesh{}).stats().builder, Builder::Apetrei);
}

TEST(Hlbvh, AutoPicksImplicitForFewRaysPerBuild) {
  // BuildOptions::rays_per_build: Implicit up to triangles / 8 rays, on crowded and even
  // scenes alike; the other rule above it and when unknown (0).
  const Mesh stadium = scenes::dense_object_in_room(5, 1000.0f);
  const Mesh soup = scenes::random_soup(10000, 12);
  for (const Mesh* mesh : {&stadium, &soup}) {
    const std::uint64_t n = mesh->triangles.size();
    SCOPED_TRACE(std::to_string(n) + " triangles");
    BuildOptions options;
    const Builder otherwise = build(test_context(), *mesh, options).stats().builder;
    EXPECT_NE(otherwise, Builder::Implicit);
    for (const auto& [rays, expected] :
         {std::pair{std::uint64_t{1}, Builder::Implicit}, std::pair{n / 8, Builder::Implicit},
          std::pair{n / 8 + 1, otherwise}, std::pair{std::uint64_t{1} << 40, otherwise},
          std::pair{std::uint64_t{0}, otherwise}}) {
      options.rays_per_build = rays;
      const Bvh bvh = build(test_context(), *mesh, options);
      EXPECT_EQ(bvh.stats().builder, expected) << rays << " rays";
      if (rays == 1) expect_sound(*mesh, bvh);
    }
    // A named builder ignores it.
    options.builder = Builder::Apetrei;
    options.rays_per_build = 1;
    EXPECT_EQ(build(test_context(), *mesh, options).stats().builder, Builder::Apetrei);
  }
  // Too few triangles for any ray count to favour Implicit (n / 8 == 0).
  BuildOptions tiny;
  tiny.rays_per_build = 1;
  EXPECT_EQ(build(test_context(), scenes::random_soup(7, 3), tiny).stats().builder,
            Builder::Apetrei);
}

// BuildOptions::hlbvh.cluster_sah: the cluster subtrees by an SAH sweep (hlbvh_cluster_sah).

TEST(HlbvhClusterSah, TracesAgreeWithTheOracleOnEveryRay) {
  struct Case {
    const char* name;
    Mesh mesh;
    unsigned cluster_bits;
  } cases[] = {{"icosphere(4)", scenes::icosphere(4), 15},
               {"random_soup(8000)", scenes::random_soup(8000, 17, 0.08f), 15},
               {"closed_room(10)", scenes::closed_room(10), 15},
               // The object's 5120 triangles in one cluster, cut into 80 runs of 64.
               {"dense_object_in_room(4), 6 bits", scenes::dense_object_in_room(4, 4.0f), 6},
               {"dense_object_in_room(4)", scenes::dense_object_in_room(4, 4.0f), 15}};
  for (const auto& c : cases) {
    for (unsigned leaf : {1u, 4u, 8u}) {
      SCOPED_TRACE(std::string(c.name) + ", max_leaf " + std::to_string(leaf));
      const Bvh bvh = build(test_context(), c.mesh, hlbvh_sah(c.cluster_bits, leaf));
      expect_sound(c.mesh, bvh);
      EXPECT_GT(bvh.stats().hlbvh.cluster_count, 1u);
      expect_oracle_agreement(c.mesh, bvh, room_and_object_rays(c.mesh, 6000, 7));
      TraceOptions stack;
      stack.traversal = Traversal::Stack;
      const std::vector<Ray> rays = random_rays(c.mesh, 2000, 3);
      const auto a = trace(test_context(), bvh, rays, stack);
      const auto b = trace(test_context(), bvh, rays);
      for (std::size_t i = 0; i < rays.size(); ++i) {
        ASSERT_EQ(a[i].prim, b[i].prim) << "ray " << i;
        ASSERT_EQ(a[i].t, b[i].t) << "ray " << i;
      }
    }
  }
}

TEST(HlbvhClusterSah, LowersTheSahCostWhereTriangleSizesVary) {
  struct Case {
    const char* name;
    Mesh mesh;
  } cases[] = {// (In a stadium of half-size 1000 the 12 walls are nearly all of the cost.)
               {"teapot in a room of half-size 4", scenes::dense_object_in_room(5, 4.0f)},
               {"demo room (big walls, small furniture)", scenes::demo()},
               {"random soup 30k, edges up to 0.1", scenes::random_soup(30000, 4)}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const Bvh ap = build(test_context(), c.mesh, apetrei(4));
    const Bvh radix = build(test_context(), c.mesh, hlbvh(15, 4));
    const Bvh sah = build(test_context(), c.mesh, hlbvh_sah(15, 4));
    expect_sound(c.mesh, sah);
    std::printf(
        "%s, %zu tris: SAH Apetrei %.4f, HLBVH %.4f, HLBVH cluster_sah %.4f (%zu "
        "clusters)\n",
        c.name, c.mesh.triangles.size(), ap.stats().sah_cost, radix.stats().sah_cost,
        sah.stats().sah_cost, sah.stats().hlbvh.cluster_count);
    EXPECT_LT(sah.stats().sah_cost, radix.stats().sah_cost);
    EXPECT_LT(sah.stats().sah_cost, ap.stats().sah_cost);
    EXPECT_GE(sah.stats().hlbvh.cluster_count,
              radix.stats().hlbvh.cluster_count);  // runs of 64 at most
    EXPECT_EQ(sah.stats().triangles, c.mesh.triangles.size());
  }
}

// BuildOptions::hlbvh.cluster_bits_max: a sphere of 81,920 triangles occupies only about 5,000
// cells of the 15-bit grid, fewer than one per 8 triangles, so cluster_sah takes the fewest more
// bits that give that many clusters (plain HLBVH's counts, which cut no runs, check both sides of
// the choice); cluster_bits_max = cluster_bits keeps the grid, and plain HLBVH never grows.
TEST(HlbvhClusterSah, ClusterBitsGrowToOneClusterPerEightTriangles) {
  const Mesh sphere = scenes::icosphere(6);
  const std::size_t n = sphere.triangles.size();
  BuildOptions grow = hlbvh(15, 4, MortonBits::Bits30);
  grow.hlbvh.cluster_sah = true;  // cluster_bits_max: the default 21
  const Bvh grown = build(test_context(), sphere, grow);
  const unsigned bits = grown.stats().hlbvh.cluster_bits;
  std::printf("icosphere(6), %zu triangles: cluster_sah takes %u bits, %zu clusters, SAH %.3f\n", n,
              bits, grown.stats().hlbvh.cluster_count, grown.stats().sah_cost);
  ASSERT_GT(bits, 15u);
  ASSERT_LE(bits, 21u);
  EXPECT_GE(grown.stats().hlbvh.cluster_count * 8, n);
  const Bvh at = build(test_context(), sphere, hlbvh(bits, 4, MortonBits::Bits30));
  const Bvh below = build(test_context(), sphere, hlbvh(bits - 1, 4, MortonBits::Bits30));
  EXPECT_EQ(at.stats().hlbvh.cluster_bits, bits);
  EXPECT_GE(at.stats().hlbvh.cluster_count * 8, n);
  EXPECT_LT(below.stats().hlbvh.cluster_count * 8, n);
  expect_sound(sphere, grown);
  expect_oracle_agreement(sphere, grown, random_rays(sphere, 6000, 4));
  const Bvh kept = build(test_context(), sphere, hlbvh_sah(15, 4, MortonBits::Bits30));
  EXPECT_EQ(kept.stats().hlbvh.cluster_bits, 15u);
  EXPECT_LT(kept.stats().hlbvh.cluster_count * 8, n);
  BuildOptions plain = hlbvh(15, 4, MortonBits::Bits30);
  plain.hlbvh.cluster_bits_max = 30;
  EXPECT_EQ(build(test_context(), sphere, plain).stats().hlbvh.cluster_bits, 15u);
  // 1000 coincident triangles and one apart: no bits give more than two clusters, so the most
  // bits are taken, and the coincident ones are cut into runs of 64 as before.
  Mesh coincident{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {5, 5, 5}, {6, 5, 5}, {5, 6, 5}}, {}};
  for (int i = 0; i < 1000; ++i) coincident.triangles.push_back({0, 1, 2});
  coincident.triangles.push_back({3, 4, 5});
  const Bvh same = build(test_context(), coincident, grow);
  EXPECT_EQ(same.stats().hlbvh.cluster_bits, 21u);
  EXPECT_EQ(same.stats().hlbvh.cluster_count, (1000u + 63) / 64 + 1);
  expect_sound(coincident, same);
}

TEST(HlbvhClusterSah, DegenerateClusters) {
  // One cluster: the Apetrei tree, cluster_sah or not.
  const Mesh soup = scenes::random_soup(5000, 5);
  const auto ap = test::download(test_context(), build(test_context(), soup, apetrei(4)));
  const Bvh one = build(test_context(), soup, hlbvh_sah(0, 4));
  EXPECT_EQ(one.stats().hlbvh.cluster_count, 1u);
  const auto tree = test::download(test_context(), one);
  ASSERT_EQ(
      std::memcmp(tree.nodes.data(), ap.nodes.data(), tree.nodes.size() * sizeof(tree.nodes[0])),
      0);
  // One cell holding everything (1000 copies of one triangle): the one cluster is cut into
  // runs as any cluster above 64 primitives, which the top tree splits.
  Mesh cell{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {}};
  for (int i = 0; i < 1000; ++i) cell.triangles.push_back({0, 1, 2});
  const Bvh runs = build(test_context(), cell, hlbvh_sah(15, 4));
  EXPECT_EQ(runs.stats().hlbvh.cluster_count, (1000u + 63) / 64);
  expect_sound(cell, runs);
  // Every primitive its own cluster: nothing to sweep, the top tree is everything.
  const Mesh small = scenes::random_soup(3000, 8, 0.05f);
  const Bvh own = build(test_context(), small, hlbvh_sah(63, 4, MortonBits::Bits63));
  EXPECT_EQ(own.stats().hlbvh.cluster_count, small.triangles.size());
  expect_sound(small, own);
  // Laid out in the top tree's order, neighbouring clusters merge into leaves (the radix
  // subtrees of plain HLBVH cannot: EveryPrimitiveItsOwnCluster).
  EXPECT_LT(own.stats().leaves, small.triangles.size());
  expect_oracle_agreement(small, own, random_rays(small, 4000, 9));
  // Equal box centres in every cluster (ties everywhere: the sweep splits by position), in
  // clusters small and large (6 bits: 1024 triangles in a handful of cells).
  const Mesh equal = equal_box_centres(1024);
  for (unsigned bits : {6u, 12u, 30u}) {
    SCOPED_TRACE("cluster_bits " + std::to_string(bits));
    const Bvh bvh = build(test_context(), equal, hlbvh_sah(bits, 4, MortonBits::Bits30));
    EXPECT_GT(bvh.stats().hlbvh.cluster_count, 1u);
    expect_sound(equal, bvh);
  }
  // A cluster above 64 primitives (the object's 5120 triangles fall into at most 8 cells of
  // 6 bits, at least 80 runs of 64) is cut into runs of at most 64, each one work-item's
  // rebuild.
  const Mesh object = scenes::dense_object_in_room(4, 4.0f);
  const Bvh radix6 = build(test_context(), object, hlbvh(6, 4));
  const Bvh sah6 = build(test_context(), object, hlbvh_sah(6, 4));
  EXPECT_GE(sah6.stats().hlbvh.cluster_count, radix6.stats().hlbvh.cluster_count + 72);
  expect_sound(object, sah6);
  // Two and three triangles far apart.
  Mesh two{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {10, 10, 10}, {11, 10, 10}, {10, 11, 10}},
           {{0, 1, 2}, {3, 4, 5}}};
  const Bvh b2 = build(test_context(), two, hlbvh_sah(30, 1));
  EXPECT_EQ(b2.stats().nodes, 1u);
  expect_sound(two, b2);
}

// One cluster of n triangles (a random soup in the unit cube) and one far triangle: with 3
// cluster bits (a 2 x 2 x 2 grid over a centroid box about 3 wide) the soup is one cluster,
// rebuilt by the private sweep (sah_small, with its termination at max_leaf) when it has at
// most 64 triangles, else first cut into ceil(n / 64) runs of equal size that the top tree
// splits by their boxes.
TEST(HlbvhClusterSah, ClustersAroundThePrivateSweepBound) {
  for (std::size_t n : {33u, 63u, 64u, 65u, 130u, 512u, 513u}) {
    const Mesh soup = scenes::random_soup(n, static_cast<std::uint32_t>(n), 0.2f);
    const std::vector<Ray> rays = random_rays(soup, 3000, 5);  // around the soup
    Mesh mesh = soup;
    const auto base = static_cast<unsigned>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{3, 3, 3}, {3.1f, 3, 3}, {3, 3.1f, 3}});
    mesh.triangles.push_back({base, base + 1, base + 2});
    for (unsigned leaf : {1u, 4u}) {
      SCOPED_TRACE(std::to_string(n) + " triangles, max_leaf " + std::to_string(leaf));
      const Bvh sah = build(test_context(), mesh, hlbvh_sah(3, leaf));
      const Bvh radix = build(test_context(), mesh, hlbvh(3, leaf));
      EXPECT_EQ(sah.stats().hlbvh.cluster_count, (n + 63) / 64 + 1);
      expect_sound(mesh, sah);
      expect_oracle_agreement(mesh, sah, rays, 0.02);  // small triangles: few hits
      // The sweep's subtree over the soup against the radix tree over the same cluster. Cut
      // into Morton runs, the soup's large overlapping triangles give runs whose boxes overlap
      // (512: 3.93 against the radix tree's 3.75): printed, not asserted.
      std::printf("%zu triangles in one cluster, max_leaf %u: SAH HLBVH %.4f, cluster_sah %.4f\n",
                  n, leaf, radix.stats().sah_cost, sah.stats().sah_cost);
      if (n <= 64) {
        EXPECT_LT(sah.stats().sah_cost, radix.stats().sah_cost);
      }
    }
  }
}

// cluster_sah keeps the 30-bit codes where Auto widens plain HLBVH's to 63 bits (a crowded
// scene): its subtrees do not use the codes. Asked for by name, 63 bits still apply.
TEST(HlbvhClusterSah, KeepsThirtyBitCodesOnACrowdedScene) {
  const Mesh mesh = scenes::dense_object_in_room(4, 1000.0f);
  const Bvh radix = build(test_context(), mesh, hlbvh(15, 4));
  const Bvh sah = build(test_context(), mesh, hlbvh_sah(15, 4));
  const Bvh sah63 = build(test_context(), mesh, hlbvh_sah(15, 4, MortonBits::Bits63));
  EXPECT_EQ(radix.stats().morton_bits, 63u);
  EXPECT_EQ(sah.stats().morton_bits, 30u);
  EXPECT_EQ(sah63.stats().morton_bits, 63u);
  std::printf(
      "teapot in a stadium: SAH HLBVH (63 bits) %.4f, cluster_sah 30 bits %.4f, 63 bits "
      "%.4f\n",
      radix.stats().sah_cost, sah.stats().sah_cost, sah63.stats().sah_cost);
  for (const Bvh* bvh : {&sah, &sah63}) {
    expect_sound(mesh, *bvh);
    EXPECT_LT(bvh->stats().sah_cost, radix.stats().sah_cost);
  }
  const Aabb object{glm::vec3(-0.01f), glm::vec3(0.01f)};
  expect_oracle_agreement(mesh, sah, random_rays(mesh, 4000, 3, object));
}

TEST(HlbvhClusterSah, SeveralLocalSizesGiveTheSameTree) {
  const Mesh mesh = scenes::dense_object_in_room(4, 4.0f);
  const auto reference =
      test::download(test_context(), build(test_context(), mesh, hlbvh_sah(9, 4)));
  for (std::size_t local : {1u, 3u, 64u}) {
    SCOPED_TRACE("local " + std::to_string(local));
    const auto tree = test::download(
        test_context(), build(test_context(), mesh, hlbvh_sah(9, 4, MortonBits::Auto, local)));
    ASSERT_EQ(test::check_tree(mesh, tree, true), "");
    ASSERT_EQ(tree.info.root, reference.info.root);
    ASSERT_EQ(tree.order, reference.order);
    ASSERT_EQ(std::memcmp(tree.nodes.data(), reference.nodes.data(),
                          tree.nodes.size() * sizeof(detail::BvhNode)),
              0);
  }
}

TEST(HlbvhClusterSah, RefitKeepsTheTopologyAndAgreesWithTheOracle) {
  for (unsigned bits : {6u, 12u}) {
    SCOPED_TRACE("cluster_bits " + std::to_string(bits));
    Mesh mesh = scenes::random_soup(4000, 23, 0.08f);
    Bvh bvh = build(test_context(), mesh, hlbvh_sah(bits, 4));
    ASSERT_GT(bvh.stats().hlbvh.cluster_count, 1u);
    const auto before = test::download(test_context(), bvh);
    detail::Pcg32 rng(6);
    for (auto& v : mesh.vertices) {
      v += 0.3f *
           glm::vec3(rng.next_float() - 0.5f, rng.next_float() - 0.5f, rng.next_float() - 0.5f);
    }
    refit(test_context(), bvh, mesh.vertices);
    const auto after = test::download(test_context(), bvh);
    test::TreeFigures f;
    ASSERT_EQ(test::check_tree(mesh, after, true, &f), "");
    EXPECT_EQ(after.info.root, before.info.root);
    EXPECT_EQ(after.info.inner_nodes, before.info.inner_nodes);
    EXPECT_EQ(after.order, before.order);
    EXPECT_NEAR(bvh.stats().sah_cost, f.sah_cost, 1e-3 * f.sah_cost);
    for (std::size_t i = 0; i < before.nodes.size(); ++i) {
      for (int side = 0; side < 2; ++side) {
        ASSERT_EQ(after.nodes[i].child[side].ref, before.nodes[i].child[side].ref);
        ASSERT_EQ(after.nodes[i].child[side].count, before.nodes[i].child[side].count);
      }
    }
    expect_oracle_agreement(mesh, bvh, random_rays(mesh, 6000, 2));
  }
}

#ifdef CLBVH_SHARED_SCENES_DIR
// The figures of benchmarks/README.md ("HLBVH cluster_sah against Embree MEDIUM"): the SAH
// cost of default HLBVH and of cluster_sah at one, four and eight primitives per leaf on the
// shared scenes (Embree's leaf1 and leafSAH_max8 conventions at 1 and 8), printed; asserted:
// the direction, and a sound tree.
TEST(HlbvhClusterSah, SharedScenesSahFigures) {
  bool any = false;
  for (const char* name : {"bunny", "sponza_dabrovic", "sibenik", "conference"}) {
    const std::filesystem::path path =
        std::filesystem::path(CLBVH_SHARED_SCENES_DIR) / (std::string(name) + ".obj");
    if (!std::filesystem::exists(path)) continue;
    any = true;
    SCOPED_TRACE(name);
    const Mesh mesh = load_obj(path.string());
    for (unsigned leaf : {1u, 4u, 8u}) {
      const Bvh radix = build(test_context(), mesh, hlbvh(15, leaf));
      const Bvh sah = build(test_context(), mesh, hlbvh_sah(15, leaf));
      std::printf("%s, max_leaf %u: SAH HLBVH %.3f, cluster_sah %.3f (%zu -> %zu clusters)\n", name,
                  leaf, radix.stats().sah_cost, sah.stats().sah_cost,
                  radix.stats().hlbvh.cluster_count, sah.stats().hlbvh.cluster_count);
      EXPECT_LT(sah.stats().sah_cost, radix.stats().sah_cost);
      if (leaf == 4) {
        const auto tree = test::download(test_context(), sah);
        // Not exact: a leaf box of -0.0 and +0.0 corners may differ from the validator's fmin.
        ASSERT_EQ(test::check_tree(mesh, tree, false), "");
      }
    }
  }
  if (!any) GTEST_SKIP() << "no shared scenes in " << CLBVH_SHARED_SCENES_DIR;
}
#endif

}  // namespace
}  // namespace clbvh
