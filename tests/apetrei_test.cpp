// The Apetrei build against Karras' top-down reference, node for node, and the tree validator
// on every kind of input that breaks LBVH builders.
#include <gtest/gtest.h>

#include <cmath>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "lib/build.hpp"
#include "lib/oracle.hpp"
#include "lib/random.hpp"
#include "lib/reference.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/tree_check.hpp"

namespace clbvh {
namespace {

using test::test_context;

// The binary Apetrei tree (width 2): these tests check its topology and nodes; the wide collapse
// of it is tested in wide_build_test.cpp.
BuildOptions apetrei(unsigned max_leaf = 1, MortonBits bits = MortonBits::Auto,
                     std::size_t local = 0) {
  BuildOptions o = test::binary();
  o.builder = Builder::Apetrei;
  o.max_leaf_size = max_leaf;
  o.morton_bits = bits;
  o.local_size = local;
  return o;
}

std::vector<std::uint64_t> sorted_keys(Context& context, const Bvh& bvh) {
  const auto& impl = bvh.impl();
  const std::size_t n = impl.prim_count;
  std::vector<std::uint64_t> keys(n);
  if (impl.stats.morton_bits == 63) {
    keys = context.impl().download<std::uint64_t>(impl.binary()->keys, n, "keys");
  } else {
    const auto k32 = context.impl().download<std::uint32_t>(impl.binary()->keys, n, "keys");
    for (std::size_t i = 0; i < n; ++i) keys[i] = k32[i];
  }
  return keys;
}

// Internal node s of the Apetrei tree must be Karras' node with split s, with the same range
// and children (leaves where the range has one position).
void expect_karras_topology(Context& context, const Bvh& bvh) {
  const auto keys = sorted_keys(context, bvh);
  ASSERT_TRUE(std::is_sorted(keys.begin(), keys.end()));
  const auto karras = ref::karras_tree(keys);
  const auto tree = test::download(context, bvh);
  const std::size_t n = keys.size();
  ASSERT_EQ(karras.size(), n - 1);
  ASSERT_EQ(tree.info.root_count, 0u);
  EXPECT_EQ(tree.info.root, karras.front().split) << "the root";
  for (const auto& k : karras) {
    const auto& node = tree.nodes[k.split];
    const std::uint32_t ends[2][2] = {{k.first, k.split}, {k.split + 1, k.last}};
    for (int side = 0; side < 2; ++side) {
      const auto& c = node.child[side];
      const auto [first, last] = ends[side];
      if (first == last) {
        ASSERT_EQ(c.count, 1u) << "node " << k.split << " side " << side << " is a leaf";
        ASSERT_EQ(c.ref, first);
      } else {
        ASSERT_EQ(c.count, 0u) << "node " << k.split << " side " << side << " is internal";
        // The internal child is the node that splits [first..last].
        const auto& child = tree.nodes[c.ref];
        (void)child;
        auto it = std::find_if(karras.begin(), karras.end(), [&](const ref::RadixNode& r) {
          return r.first == first && r.last == last;
        });
        ASSERT_NE(it, karras.end());
        ASSERT_EQ(c.ref, it->split) << "node " << k.split << " side " << side;
      }
    }
  }
}

void expect_sound(const Mesh& mesh, const Bvh& bvh, bool exact = true) {
  const auto tree = test::download(test_context(), bvh);
  test::TreeFigures f;
  const std::string problem = test::check_tree(mesh, tree, exact, &f);
  ASSERT_EQ(problem, "");
  EXPECT_EQ(bvh.stats().nodes, f.inner);
  EXPECT_EQ(bvh.stats().leaves, f.leaves);
  EXPECT_EQ(bvh.stats().depth, f.depth);
}

Mesh coincident_triangles(std::size_t n) {
  Mesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  m.triangles.assign(n, glm::uvec3(0, 1, 2));
  return m;
}

TEST(Apetrei, TopologyEqualsKarrasOnRandomSoup) {
  for (std::size_t n : {2u, 3u, 5u, 17u, 1000u, 65537u}) {
    SCOPED_TRACE("n = " + std::to_string(n));
    const Mesh mesh = scenes::random_soup(n, static_cast<std::uint32_t>(n));
    const Bvh bvh = build(test_context(), mesh, apetrei(1, MortonBits::Bits30));
    expect_karras_topology(test_context(), bvh);
    expect_sound(mesh, bvh);
    EXPECT_EQ(bvh.stats().nodes, n - 1);
    EXPECT_EQ(bvh.stats().leaves, n);
  }
}

TEST(Apetrei, TopologyEqualsKarrasWith63BitCodes) {
  const Mesh mesh = scenes::random_soup(20000, 7);
  const Bvh bvh = build(test_context(), mesh, apetrei(1, MortonBits::Bits63));
  EXPECT_EQ(bvh.stats().morton_bits, 63u);
  expect_karras_topology(test_context(), bvh);
  expect_sound(mesh, bvh);
}

TEST(Apetrei, DuplicateMortonCodesGiveABalancedTree) {
  // All codes equal: the position tie-break must split evenly, not chain.
  const Mesh mesh = coincident_triangles(4096);
  const Bvh bvh = build(test_context(), mesh, apetrei(1, MortonBits::Bits30));
  expect_karras_topology(test_context(), bvh);
  expect_sound(mesh, bvh);
  EXPECT_EQ(bvh.stats().depth, 12u) << "4096 equal keys split by position: a perfect tree";
  EXPECT_EQ(bvh.stats().duplicate_codes, 4095u);
}

// BuildOptions::local_size's contract for the Apetrei kernel: above 256 on devices other than
// GPUs (and above the kernel's own limit anywhere) it is lowered, Stats::local_size_lowered
// says to what, and the tree is the same; a size that fits is used as given.
TEST(Apetrei, LargeExplicitSizesAreLoweredAndReported) {
  const Mesh mesh = scenes::random_soup(3001, 12);
  auto& ctx = test_context().impl();
  const auto reference = test::download(test_context(), build(test_context(), mesh, apetrei(4)));
  const std::size_t limit =
      ctx.launch_limit(ctx.kernel("build/apetrei.cl", "apetrei_build")).max_local;
  const std::size_t cap = test_context().device_type() == DeviceType::Gpu
                              ? limit
                              : std::min(limit, detail::kApetreiMaxLocal);
  const std::size_t asked = ctx.limits().max_work_group;
  const Bvh bvh = build(test_context(), mesh, apetrei(4, MortonBits::Auto, asked));
  EXPECT_EQ(bvh.stats().local_size_lowered, asked > cap ? cap : 0u) << "asked " << asked;
  const auto tree = test::download(test_context(), bvh);
  ASSERT_EQ(tree.nodes.size(), reference.nodes.size());
  EXPECT_EQ(std::memcmp(tree.nodes.data(), reference.nodes.data(),
                        tree.nodes.size() * sizeof(detail::BvhNode)),
            0);
  EXPECT_EQ(build(test_context(), mesh, apetrei(4, MortonBits::Auto, 8)).stats().local_size_lowered,
            0u);
}

TEST(Apetrei, SeveralLocalSizesGiveTheSameTree) {
  // Siblings in different, concurrently running work-groups only meet at tiny local sizes on
  // PoCL; barrier and fence bugs show there first.
  const Mesh mesh = scenes::random_soup(30001, 11);
  const auto reference = test::download(test_context(), build(test_context(), mesh, apetrei(4)));
  for (std::size_t local : {1u, 2u, 4u, 64u, 256u}) {
    SCOPED_TRACE("local " + std::to_string(local));
    const Bvh bvh = build(test_context(), mesh, apetrei(4, MortonBits::Auto, local));
    const auto tree = test::download(test_context(), bvh);
    ASSERT_EQ(tree.info.root, reference.info.root);
    ASSERT_EQ(std::memcmp(tree.nodes.data(), reference.nodes.data(),
                          tree.nodes.size() * sizeof(detail::BvhNode)),
              0);
    EXPECT_EQ(tree.info.sah_cost, reference.info.sah_cost);
  }
}

void expect_same_info(const detail::BuildInfo& a, const detail::BuildInfo& b) {
  EXPECT_EQ(a.root, b.root);
  EXPECT_EQ(a.root_count, b.root_count);
  EXPECT_EQ(a.depth, b.depth);
  EXPECT_EQ(a.inner_nodes, b.inner_nodes);
  EXPECT_EQ(a.leaves, b.leaves);
  EXPECT_EQ(a.sah_cost, b.sah_cost);
  EXPECT_EQ(std::memcmp(a.root_lo, b.root_lo, sizeof a.root_lo), 0);
  EXPECT_EQ(std::memcmp(a.root_hi, b.root_hi, sizeof a.root_hi), 0);
}

// Every chunk (sorted leaves per work-item, kernels/build/apetrei.cl) must give the tree of chunk
// 1, the paper's one leaf per work-item, bit for bit: on CPU devices the default sweeps 64 leaves
// per work-item and meets the others through the exchange only at the chunk edges. Odd chunks
// put the edges everywhere; tiny local sizes make neighbouring chunks run concurrently.
TEST(Apetrei, EveryChunkGivesTheSameTree) {
  auto& ctx = test_context().impl();
  struct Case {
    const char* name;
    Mesh mesh;
    BuildOptions options;
  };
  BuildOptions hlbvh = test::binary();
  hlbvh.builder = Builder::Hlbvh;
  hlbvh.max_leaf_size = 4;
  std::vector<Case> cases = {
      {"soup, leaf 1", scenes::random_soup(30001, 11), apetrei(1)},
      {"soup, leaf 4", scenes::random_soup(30001, 11), apetrei(4)},
      {"teapot in a stadium, 63 bits", scenes::dense_object_in_room(4, 1000.0f), apetrei(4)},
      {"equal codes", coincident_triangles(3001), apetrei(4, MortonBits::Bits30)},
      {"hlbvh clusters", scenes::random_soup(30001, 12), hlbvh},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    ctx.set_local_size("apetrei_chunk", 1);
    const auto reference = test::download(test_context(), build(test_context(), c.mesh, c.options));
    Mesh moved = c.mesh;
    for (auto& v : moved.vertices) v = {v.x * 1.5f, v.y + 0.25f * v.x, v.z};
    Bvh refitted = build(test_context(), c.mesh, c.options);
    refit(test_context(), refitted, moved.vertices);
    const auto reference_refit = test::download(test_context(), refitted);
    for (std::size_t chunk : {2u, 3u, 17u, 64u, 128u}) {
      for (std::size_t local : {1u, 64u}) {
        SCOPED_TRACE("chunk " + std::to_string(chunk) + ", local " + std::to_string(local));
        ctx.set_local_size("apetrei_chunk", chunk);
        BuildOptions o = c.options;
        o.local_size = local;
        Bvh bvh = build(test_context(), c.mesh, o);
        const auto tree = test::download(test_context(), bvh);
        ASSERT_EQ(tree.nodes.size(), reference.nodes.size());
        ASSERT_EQ(std::memcmp(tree.nodes.data(), reference.nodes.data(),
                              tree.nodes.size() * sizeof(detail::BvhNode)),
                  0);
        expect_same_info(tree.info, reference.info);
        refit(test_context(), bvh, moved.vertices);
        const auto after = test::download(test_context(), bvh);
        ASSERT_EQ(std::memcmp(after.nodes.data(), reference_refit.nodes.data(),
                              after.nodes.size() * sizeof(detail::BvhNode)),
                  0);
        expect_same_info(after.info, reference_refit.info);
      }
    }
  }
  ctx.erase_local_size("apetrei_chunk");
}

TEST(Apetrei, TinyMeshes) {
  const Bvh empty = build(test_context(), Mesh{}, apetrei());
  EXPECT_EQ(empty.stats().nodes, 0u);
  EXPECT_EQ(empty.stats().leaves, 0u);
  EXPECT_EQ(empty.impl().info.root, CLBVH_INVALID);

  Mesh one{{{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}};
  const Bvh b1 = build(test_context(), one, apetrei());
  EXPECT_EQ(b1.stats().nodes, 0u);
  EXPECT_EQ(b1.stats().leaves, 1u);
  EXPECT_EQ(b1.stats().depth, 0u);
  EXPECT_EQ(b1.impl().info.root_count, 1u);
  expect_sound(one, b1);

  Mesh two = scenes::random_soup(2, 3);
  const Bvh b2 = build(test_context(), two, apetrei(1));
  EXPECT_EQ(b2.stats().nodes, 1u);
  EXPECT_EQ(b2.stats().leaves, 2u);
  EXPECT_EQ(b2.stats().depth, 1u);
  expect_sound(two, b2);
}

TEST(Apetrei, AllCentroidsEqual) {
  // Different triangles with one centroid: every code is 0, the box still covers them all.
  Mesh mesh;
  for (int i = 0; i < 300; ++i) {
    const float s = 1.0f + static_cast<float>(i);
    const auto base = static_cast<unsigned>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{-s, -s, 0}, {s, -s, 0}, {0, 2 * s, 0}});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  for (unsigned leaf : {1u, 4u}) {
    const Bvh bvh = build(test_context(), mesh, apetrei(leaf));
    expect_sound(mesh, bvh);
  }
}

TEST(Apetrei, CollapseLowersTheSahCost) {
  const Mesh mesh = scenes::icosphere(5);
  const Bvh one = build(test_context(), mesh, apetrei(1));
  const Bvh four = build(test_context(), mesh, apetrei(4));
  const Bvh eight = build(test_context(), mesh, apetrei(8));
  expect_sound(mesh, one);
  expect_sound(mesh, four);
  expect_sound(mesh, eight);
  EXPECT_LT(four.stats().sah_cost, one.stats().sah_cost);
  EXPECT_LE(eight.stats().sah_cost, four.stats().sah_cost);
  EXPECT_LT(four.stats().leaves, one.stats().leaves);
  const auto tree = test::download(test_context(), eight);
  test::TreeFigures f;
  ASSERT_EQ(test::check_tree(mesh, tree, true, &f), "");
  EXPECT_LE(f.max_leaf, 8u);
  std::printf("icosphere(5) %zu tris: SAH leaf1 %.3f, leaf<=4 %.3f, leaf<=8 %.3f\n",
              mesh.triangles.size(), one.stats().sah_cost, four.stats().sah_cost,
              eight.stats().sah_cost);
}

TEST(Apetrei, TeapotInAStadiumSwitchesTo63Bits) {
  const Mesh mesh = scenes::dense_object_in_room(5, 1000.0f);
  const Bvh bvh = build(test_context(), mesh, apetrei(4));
  EXPECT_EQ(bvh.stats().morton_bits, 63u) << bvh.stats().duplicate_codes << " duplicates";
  expect_sound(mesh, bvh);
  const Bvh narrow = build(test_context(), mesh, apetrei(4, MortonBits::Bits30));
  expect_sound(mesh, narrow);
  std::printf(
      "teapot in stadium %zu tris: %zu duplicate 30-bit codes; SAH 30 bits %.2f, 63 bits "
      "%.2f; depth %zu / %zu\n",
      mesh.triangles.size(), bvh.stats().duplicate_codes, narrow.stats().sah_cost,
      bvh.stats().sah_cost, narrow.stats().depth, bvh.stats().depth);
}

TEST(Apetrei, HugeFarAndTinyCoordinates) {
  for (float scale : {1e30f, 1e-30f}) {
    Mesh mesh = scenes::random_soup(5000, 9);
    for (auto& v : mesh.vertices) v *= scale;
    expect_sound(mesh, build(test_context(), mesh, apetrei(4)));
  }
  Mesh far = scenes::random_soup(5000, 10);
  for (auto& v : far.vertices) v = v * 10.0f + glm::vec3(1e5f);
  expect_sound(far, build(test_context(), far, apetrei(4)));
}

TEST(Apetrei, RefitRecomputesBoxesAndKeepsTopology) {
  Mesh mesh = scenes::icosphere(4);
  Bvh bvh = build(test_context(), mesh, apetrei(4));
  const auto before = test::download(test_context(), bvh);
  const double sah_before = bvh.stats().sah_cost;
  // A large deformation: stretch and twist.
  for (auto& v : mesh.vertices) {
    const float a = 2.0f * v.y;
    v = {v.x * std::cos(a) - v.z * std::sin(a), 3.0f * v.y, v.x * std::sin(a) + v.z * std::cos(a)};
  }
  refit(test_context(), bvh, mesh.vertices);
  const auto after = test::download(test_context(), bvh);
  ASSERT_EQ(test::check_tree(mesh, after, true), "");
  EXPECT_EQ(after.info.root, before.info.root);
  EXPECT_EQ(after.info.leaves, before.info.leaves);
  EXPECT_EQ(after.info.inner_nodes, before.info.inner_nodes);
  for (std::size_t i = 0; i < before.nodes.size(); ++i) {
    for (int side = 0; side < 2; ++side) {
      ASSERT_EQ(after.nodes[i].child[side].ref, before.nodes[i].child[side].ref);
      ASSERT_EQ(after.nodes[i].child[side].count, before.nodes[i].child[side].count);
    }
  }
  std::printf("refit after twist: SAH %.2f -> %.2f\n", sah_before, bvh.stats().sah_cost);
}

TEST(Apetrei, TracesAfterRefitAgreeWithTheOracleOnTheMovedMesh) {
  Mesh mesh = scenes::random_soup(3000, 21, 0.08f);
  Bvh bvh = build(test_context(), mesh, apetrei(4));
  // Move every vertex far (up to a third of the scene), as a deforming mesh would.
  detail::Pcg32 rng(5);
  for (auto& v : mesh.vertices) {
    v += 0.33f *
         glm::vec3(rng.next_float() - 0.5f, rng.next_float() - 0.5f, rng.next_float() - 0.5f);
  }
  refit(test_context(), bvh, mesh.vertices);
  std::vector<Ray> rays;
  for (int i = 0; i < 20000; ++i) {
    const glm::vec3 o(rng.next_float() * 1.6f - 0.3f, rng.next_float() * 1.6f - 0.3f, -1.0f);
    const glm::vec3 target(rng.next_float(), rng.next_float(), rng.next_float());
    rays.push_back({o, 0.0f, target - o, INFINITY});
  }
  const auto hits = trace(test_context(), bvh, rays);
  const auto any = occluded(test_context(), bvh, rays);
  const auto want = ref::trace_brute(mesh, rays);
  std::size_t hit_count = 0;
  for (std::size_t i = 0; i < rays.size(); ++i) {
    ASSERT_EQ(hits[i].prim, want[i].prim) << "ray " << i;
    ASSERT_EQ(hits[i].t, want[i].t) << "ray " << i;
    ASSERT_EQ(any[i], want[i].prim != kMiss) << "ray " << i;
    hit_count += want[i].prim != kMiss;
  }
  EXPECT_GT(hit_count, rays.size() / 4);
}

TEST(Apetrei, RefitRejectsWrongInput) {
  Mesh mesh = scenes::icosphere(1);
  Bvh bvh = build(test_context(), mesh, apetrei());
  std::vector<glm::vec3> fewer(mesh.vertices.begin(), mesh.vertices.end() - 1);
  EXPECT_THROW(refit(test_context(), bvh, fewer), Error);
  auto bad = mesh.vertices;
  bad[3].y = NAN;
  EXPECT_THROW(refit(test_context(), bvh, bad), Error);
  Bvh unbuilt;
  EXPECT_THROW(refit(test_context(), unbuilt, mesh.vertices), Error);
}

TEST(Apetrei, StatsAreReported) {
  const Mesh mesh = scenes::random_soup(10000, 12);
  const Bvh bvh = build(test_context(), mesh, apetrei(4));
  const auto& s = bvh.stats();
  EXPECT_EQ(s.triangles, 10000u);
  EXPECT_EQ(s.builder, Builder::Apetrei);
  EXPECT_EQ(s.morton_bits, 30u);
  EXPECT_GT(s.bytes, 10000u * (sizeof(detail::TriVerts) + 4));
  EXPECT_GT(s.build_ms, 0.0);
  EXPECT_GT(s.stages.sort_ms, 0.0);
  EXPECT_GT(s.stages.build_ms, 0.0);
  EXPECT_GT(s.sah_cost, 1.0);
}

TEST(Apetrei, BadInputIsRefused) {
  Mesh nan_mesh = scenes::random_soup(10, 1);
  nan_mesh.vertices[4].x = NAN;
  EXPECT_THROW(build(test_context(), nan_mesh), Error);
  Mesh bad_index = scenes::random_soup(10, 1);
  bad_index.triangles[3].y = 1000;
  EXPECT_THROW(build(test_context(), bad_index), Error);
  BuildOptions o;
  o.builder = Builder::Implicit;
  o.implicit.leaf_size = 3;  // not a power of two: a clear error, not another leaf size
  EXPECT_THROW(build(test_context(), scenes::random_soup(10, 1), o), Error);
}

TEST(Apetrei, MeshLargerThanTheAllocationLimitIsRefused) {
  ContextOptions small;
  small.max_alloc_bytes = 64 * 1024;
  Context context(small);
  const Mesh mesh = scenes::random_soup(20000, 1);
  try {
    build(context, mesh);
    FAIL() << "expected clbvh::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("exceeds"), std::string::npos) << e.what();
  }
  // The context stays usable for what fits.
  const Bvh small_bvh = build(context, scenes::random_soup(100, 2));
  EXPECT_EQ(small_bvh.stats().leaves > 0, true);
}

}  // namespace
}  // namespace clbvh
