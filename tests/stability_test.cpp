// The stability suite (issue 8): every builder x traversal pushed to where its method degrades
// or breaks, each answer compared with the brute-force oracle bit for bit (closest hit: prim, t,
// u, v; any hit: occluded == oracle hit). The cases themselves (scenes, rays, the run of one
// builder x traversal) are in tests/support/stability.hpp, shared with `clbvh bench
// --stability`, which prints their table (benchmarks/README.md). Each test prints what each
// build reached (depth, SAH cost) and what the library did, as [   NOTE   ] lines.
//
// Builders: kStabilityBuilders (Apetrei, Hlbvh, Implicit with exact and quantised boxes, Auto).
#include "tests/support/stability.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "host/bvh_impl.hpp"
#include "host/context_impl.hpp"
#include "lib/oracle.hpp"
#include "lib/stackless.hpp"
#include "lib/trace.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/test_context.hpp"
#include "tests/support/tree_check.hpp"

namespace clbvh {
namespace {

using test::kInf;
using test::kNaN;
using test::StabilityCase;
using test::StabilityRun;

using test::message_of;

// A case with the oracle's answers, computed once per process.
struct Prepared {
  StabilityCase c;
  std::vector<Hit> expected;
};

const Prepared& prepared(const std::string& name) {
  static std::map<std::string, Prepared> cache;
  if (auto it = cache.find(name); it != cache.end()) return it->second;
  Prepared p;
  p.c = test::stability_case(name);
  p.expected = ref::trace_brute(p.c.mesh, p.c.rays);
  return cache.emplace(name, std::move(p)).first->second;
}

// The runs of one case, keyed by "builder/traversal".
using Runs = std::map<std::string, StabilityRun>;

// Runs case `name` for every builder x traversal, expects no mismatch (and no leak for a closed
// case) and a sound tree, and prints each build's figures.
Runs check_case(const std::string& name) {
  const Prepared& p = prepared(name);
  Context& ctx = test::test_context();
  Runs runs;
  std::size_t oracle_hits = 0;
  for (const Hit& h : p.expected) oracle_hits += h.prim != kMiss;
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    {
      // The tree itself: every primitive once, boxes enclosing their contents.
      BuildOptions options = p.c.options;
      b.apply(options);
      const Bvh bvh = build(ctx, p.c.mesh, options);
      if (!p.c.mesh.triangles.empty()) {
        const test::HostTree tree = test::download(ctx, bvh);
        EXPECT_EQ(test::check_tree(p.c.mesh, tree, false), "") << name << " (" << b.name << ")";
      }
    }
    for (const test::TraversalChoice& t : test::kStabilityTraversals) {
      if (!test::distinct_run(b, t)) continue;
      const std::string what = name + " (" + b.name + ", " + t.name + ")";
      StabilityRun run = test::run_against_oracle(ctx, p.c, p.expected, b, t);
      EXPECT_EQ(run.closest_mismatches, 0u)
          << what << ": closest hits differ from the oracle; " << run.first_mismatch;
      EXPECT_EQ(run.any_mismatches, 0u)
          << what << ": any-hit answers differ from the oracle; " << run.first_mismatch;
      if (p.c.closed) {
        EXPECT_EQ(run.leaks, 0u) << what << ": rays escaped a closed mesh";
      }
      EXPECT_EQ(run.stats.stackless.fallback,
                run.stats.width > 2 || run.stats.depth > detail::kMaxStacklessDepth)
          << what;
      std::printf("[   NOTE   ] %-46s %-8s %-9s depth %3zu SAH %9.2f  %s\n", name.c_str(), b.name,
                  t.name, run.stats.depth, run.stats.sah_cost, run.did.c_str());
      runs.emplace(std::string(b.name) + "/" + t.name, std::move(run));
    }
  }
  std::printf("[   NOTE   ] %s: %zu triangles, %zu rays, %zu hit (oracle)\n", name.c_str(),
              p.c.mesh.triangles.size(), p.c.rays.size(), oracle_hits);
  return runs;
}

const StabilityRun& run_of(const Runs& runs, const char* key) { return runs.at(key); }

// --- Morton collapse -------------------------------------------------------------------------

// Every centroid is the origin, so every Morton code is 0 at both widths: the radix tree splits
// at the middle of each equal-code range (a balanced tree over boxes that all overlap).
TEST(Stability, MortonCollapseAllCentroidsEqual) {
  const Runs runs = check_case("morton: all centroids equal");
  const StabilityRun& a = run_of(runs, "apetrei/stack");
  EXPECT_EQ(a.stats.duplicate_codes, a.stats.triangles - 1) << "every 30-bit code is the same";
  EXPECT_EQ(a.stats.morton_bits, 63u) << "Auto widens the codes (in vain here)";
  EXPECT_EQ(run_of(runs, "auto/stack").stats.builder, Builder::Hlbvh);
  EXPECT_EQ(run_of(runs, "hlbvh/stack").stats.hlbvh.cluster_count, 1u) << "one cell, one cluster";
  // With one cluster, HLBVH is exactly the Apetrei tree.
  EXPECT_DOUBLE_EQ(run_of(runs, "hlbvh/stack").stats.sah_cost, a.stats.sah_cost);
  // A balanced tree over 1000 primitives: depth near log2(1000 / max_leaf_size).
  EXPECT_LE(a.stats.depth, 12u);
}

// 3000 copies of one triangle: every tie at equal t goes to the smallest index, whatever leaf
// the copy landed in.
TEST(Stability, MortonCollapseCoincidentTriangles) {
  const Runs runs = check_case("morton: 3000 coincident triangles");
  const Prepared& p = prepared("morton: 3000 coincident triangles");
  std::size_t copy_hits = 0;
  for (const Hit& h : p.expected) {
    if (h.prim >= 200 && h.prim != kMiss) {
      ++copy_hits;
      ASSERT_EQ(h.prim, 200u) << "the oracle breaks ties by the smallest index";
    }
  }
  EXPECT_GT(copy_hits, 100u) << "too few rays hit the copies to test anything";
  EXPECT_EQ(run_of(runs, "apetrei/stack").stats.morton_bits, 63u);
  EXPECT_EQ(run_of(runs, "auto/stack").stats.builder, Builder::Hlbvh);
}

// The scene box has zero extent on z: the Morton grid quantises that axis to one cell.
TEST(Stability, MortonCollapseFlatScene) {
  const Runs runs = check_case("morton: flat scene (z extent 0)");
  for (const auto& [key, run] : runs) EXPECT_GT(run.stats.sah_cost, 0.0) << key;
}

// A teapot in a stadium: 5120 small triangles within 0.01 of the origin and 12 walls at +-1000.
// 30-bit codes put the object into a handful of cells (their duplicate count says how many
// primitives share a code); Auto widens to 63 bits and takes HLBVH, whose SAH top levels
// recover a lower SAH cost than the Apetrei tree (benchmarks/README.md: 22-41% on such
// scenes).
TEST(Stability, MortonCollapseTeapotInAStadium) {
  const Runs runs = check_case("morton: teapot in a stadium");
  const StabilityRun& apetrei = run_of(runs, "apetrei/stack");
  const StabilityRun& hlbvh = run_of(runs, "hlbvh/stack");
  const StabilityRun& automatic = run_of(runs, "auto/stack");
  EXPECT_EQ(apetrei.stats.morton_bits, 63u) << apetrei.stats.duplicate_codes << " duplicates";
  EXPECT_EQ(automatic.stats.builder, Builder::Hlbvh);
  // Auto's tree is HLBVH's at Auto's width (wide with the cpu kernel shape): the same SAH cost.
  BuildOptions same_width;
  same_width.builder = Builder::Hlbvh;
  same_width.width = automatic.stats.width;
  const Prepared& teapot = prepared("morton: teapot in a stadium");
  EXPECT_DOUBLE_EQ(automatic.stats.sah_cost,
                   build(test::test_context(), teapot.c.mesh, same_width).stats().sah_cost);
  EXPECT_LT(hlbvh.stats.sah_cost, apetrei.stats.sah_cost) << "HLBVH recovers quality";

  // The collapse itself: Apetrei over 30-bit codes (what Auto avoids).
  const Prepared& p = prepared("morton: teapot in a stadium");
  BuildOptions narrow = test::binary();  // against the binary HLBVH tree
  narrow.builder = Builder::Apetrei;
  narrow.morton_bits = MortonBits::Bits30;
  const Bvh collapsed = build(test::test_context(), p.c.mesh, narrow);
  std::printf(
      "[   NOTE   ] teapot in a stadium: %zu of %zu primitives repeat a 30-bit code; SAH "
      "apetrei-30 %.2f (depth %zu), apetrei-63 %.2f (depth %zu), hlbvh %.2f (depth %zu, "
      "%zu clusters), ratio hlbvh / apetrei-63 %.3f\n",
      collapsed.stats().duplicate_codes, p.c.mesh.triangles.size(), collapsed.stats().sah_cost,
      collapsed.stats().depth, apetrei.stats.sah_cost, apetrei.stats.depth, hlbvh.stats.sah_cost,
      hlbvh.stats.depth, hlbvh.stats.hlbvh.cluster_count,
      hlbvh.stats.sah_cost / apetrei.stats.sah_cost);
  EXPECT_GT(collapsed.stats().duplicate_codes, p.c.mesh.triangles.size() / 2);
  EXPECT_LT(hlbvh.stats.sah_cost, collapsed.stats().sah_cost);
}

// --- Deep trees ------------------------------------------------------------------------------

// Deeper than the 63 levels of Binder-Keller's 64-bit keys and than the default 64-entry stack:
// Stackless runs the stack kernel (Stats::stackless.fallback), the stack kernel sizes its stack
// from the depth, and every answer is still the oracle's.
TEST(Stability, DeepTreeBeyond63LevelsAndTheStack) {
  const Runs runs = check_case("deep: geometric series, 1024 at the corner");
  const StabilityRun& a = run_of(runs, "apetrei/stackless");
  EXPECT_GT(a.stats.depth, 64u) << "the Apetrei tree is a 63-level chain over 1024 primitives";
  EXPECT_TRUE(a.stats.stackless.fallback);
  EXPECT_GT(detail::stack_size_for_depth(static_cast<std::uint32_t>(a.stats.depth)), 64u);
  EXPECT_NE(a.did.find("stack kernel"), std::string::npos) << a.did;
  // HLBVH splits the chain by SAH above its clusters; whatever depth it reaches, the fallback
  // follows the depth (checked in check_case for every run).
}

// A shallower chain under Auto codes: the chain crowds the 30-bit grid (every 2^-i below
// 2^-10 falls into the corner's cell), but fewer than BuildOptions::wide_codes_threshold of
// the codes repeat, so Auto keeps 30 bits and the corner's cell becomes one balanced subtree
// instead of a chain; with either width the tree stays within the stackless limit or falls
// back, as the depth says (check_case).
TEST(Stability, DeepTreeUnderAutoCodes) {
  const Runs runs = check_case("deep: geometric series, 16 at the corner");
  const Bvh::Stats& s = run_of(runs, "apetrei/stack").stats;
  const double fraction = static_cast<double>(s.duplicate_codes) / static_cast<double>(s.triangles);
  std::printf("[   NOTE   ] %zu of %zu 30-bit codes repeat (%.2f)\n", s.duplicate_codes,
              s.triangles, fraction);
  EXPECT_GT(fraction, BuildOptions{}.duplicate_threshold) << "the chain crowds the grid";
  EXPECT_LE(fraction, BuildOptions{}.wide_codes_threshold);
  EXPECT_EQ(s.morton_bits, 30u);
  EXPECT_EQ(run_of(runs, "auto/stack").stats.builder, Builder::Hlbvh);
}

// --- Precision -------------------------------------------------------------------------------

TEST(Stability, PrecisionFarFromTheOrigin) {
  check_case("precision: 1e5 from the origin, details of 1");
}

TEST(Stability, PrecisionTinyScene) { check_case("precision: scene of size 1e-6"); }

// Extents of 1e30: the edge functions are products of two coordinates relative to the ray
// origin, so beyond sqrt(FLT_MAX) ~ 1.8e19 they overflow to infinity and the watertight test
// misses (an inf - inf is NaN, a product of infinities fails the sign test): a documented
// limitation (README.md, "Numerical limits"), the same in kernels and oracle, so the BVH still
// agrees with the oracle on every ray; the library reports no error. The test pins that both
// miss (almost) everything there.
TEST(Stability, PrecisionHugeExtentsMissAsDocumented) {
  const Runs runs = check_case("precision: extents of 1e30");
  const Prepared& p = prepared("precision: extents of 1e30");
  std::size_t hits = 0;
  for (const Hit& h : p.expected) hits += h.prim != kMiss;
  std::printf("[   NOTE   ] extents of 1e30: the oracle hits %zu of %zu rays\n", hits,
              p.c.rays.size());
  EXPECT_LT(hits, p.c.rays.size() / 100) << "the float test overflows at 1e30";
  // The same scene at 1e15 is traced normally (trace_test.cpp, HugeCoordinates).
}

TEST(Stability, PrecisionMixedScales) { check_case("precision: mixed scales 1e-3 .. 1e4"); }

TEST(Stability, PrecisionRaysStartingOnSurfaces) {
  check_case("precision: rays from surfaces (tmin 0, small)");
}

TEST(Stability, PrecisionGrazingEdges) { check_case("precision: grazing edges"); }

TEST(Stability, PrecisionAxisParallelSignedZeros) {
  check_case("precision: axis-parallel, +-0 components");
}

TEST(Stability, PrecisionHugeAndDenormalDirections) {
  check_case("precision: huge and denormal directions");
}

// Scene scale 1e-16 with unit directions: the scaled distance T (an edge function, i.e. a
// squared length, times a distance: ~1e-48) underflows to 0, so t = 0 for hits at different
// true distances (from ~1e-12 on, T is denormal and t loses precision). The BVH culls boxes farther
// than the closest t found, so among triangles whose t collapsed to the same value it may report
// another than the oracle's smallest index (documented in README.md, "Numerical limits"). What
// holds: occluded() agrees with the oracle exactly, every reported hit is a real float hit of its
// triangle (the oracle's test gives the same bits), and its t equals the oracle's closest t.
TEST(Stability, PrecisionUnderflowAtTinyScaleIsDocumented) {
  const Mesh mesh = scenes::icosphere(2, glm::vec3(0.0f), 1e-16f);
  test::RayMaker rm(230);
  std::vector<Ray> rays;
  for (int i = 0; i < 4000; ++i) {
    const glm::vec3 target = rm.on_triangle(mesh, rm.index(mesh.triangles.size()));
    const glm::vec3 o = 3e-16f * glm::normalize(rm.direction());
    rays.push_back({o, 0.0f, glm::normalize(target - o), kInf});
  }
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  Context& ctx = test::test_context();
  std::size_t other_prim = 0, hits = 0, zero_t = 0;
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    const Bvh bvh = build(ctx, mesh, options);
    for (const test::TraversalChoice& t : test::kStabilityTraversals) {
      TraceOptions to;
      t.apply(to);
      const std::vector<Hit> got = trace(ctx, bvh, rays, to);
      const std::vector<std::uint8_t> any = occluded(ctx, bvh, rays, to);
      for (std::size_t i = 0; i < rays.size(); ++i) {
        const std::string what = std::string(b.name) + "/" + t.name + " ray " + std::to_string(i) +
                                 " " + test::describe(rays[i]);
        ASSERT_EQ(any[i], expected[i].prim != kMiss ? 1 : 0) << what;
        ASSERT_EQ(got[i].prim == kMiss, expected[i].prim == kMiss) << what;
        if (got[i].prim == kMiss) continue;
        ++hits;
        ASSERT_EQ(test::bits(got[i].t), test::bits(expected[i].t)) << what;
        const glm::uvec3 tri = mesh.triangles[got[i].prim];
        const ref::WatertightRay wray(rays[i]);
        Hit own = ref::kNoHit;
        ASSERT_TRUE(ref::intersect_triangle(wray, rays[i], mesh.vertices[tri.x],
                                            mesh.vertices[tri.y], mesh.vertices[tri.z], own.t,
                                            own.u, own.v))
            << what << ": " << test::describe(got[i]) << " is no hit of its triangle";
        own.prim = got[i].prim;
        ASSERT_TRUE(test::same_hit(own, got[i])) << what;
        other_prim += got[i].prim != expected[i].prim;
        zero_t += got[i].t == 0.0f;
      }
    }
  }
  std::printf(
      "[   NOTE   ] scene size 1e-16: %zu of %zu hits at t = 0 (underflow), %zu name "
      "another triangle than the oracle's smallest index at the same t\n",
      zero_t, hits, other_prim);
  EXPECT_GT(zero_t, hits / 2) << "the distance underflows at this scale";
  EXPECT_GT(hits, rays.size());
}

// --- Watertightness --------------------------------------------------------------------------

TEST(Stability, WatertightIcosphere) { check_case("watertight: icosphere"); }

TEST(Stability, WatertightBoxOfSubdividedQuads) {
  check_case("watertight: box of subdivided quads");
}

// --- Degenerate primitives -------------------------------------------------------------------

// Zero-area triangles (two or three equal vertices, all three indices equal) are never hit:
// their edge functions cancel exactly. Collinear triangles of three distinct vertices may be
// hit where the shear's rounding opens them into a sliver (documented in lib/oracle.hpp and
// README.md), but never with a t outside the triangle's extent along the ray.
TEST(Stability, DegeneratePrimitivesMixedWithNormalOnes) {
  const Runs runs = check_case("degenerate: zero-area and collinear mixed in");
  const Prepared& p = prepared("degenerate: zero-area and collinear mixed in");
  const Mesh& mesh = p.c.mesh;
  std::size_t collinear_hits = 0;
  for (const auto& [key, run] : runs) {
    for (std::size_t i = 0; i < p.c.rays.size(); ++i) {
      const Hit& h = run.hits[i];
      if (h.prim == kMiss || h.prim < 320) continue;
      const glm::uvec3 t = mesh.triangles[h.prim];
      const glm::vec3 a = mesh.vertices[t.x], b = mesh.vertices[t.y], c = mesh.vertices[t.z];
      ASSERT_FALSE(a == b || b == c || a == c)
          << key << ": hit a triangle with two equal vertices, prim " << h.prim << " "
          << test::describe(p.c.rays[i]) << " " << test::describe(h);
      ++collinear_hits;
      // t lies within the triangle's extent along the ray: between the parameters where the
      // ray crosses the planes through its vertices normal to the ray's major axis kz (t is a
      // convex combination of those when U, V, W share a sign). Across the ray the point may
      // be off the segment by up to its length (U, V, W are rounding noise there).
      const Ray& r = p.c.rays[i];
      const ref::WatertightRay wray(r);
      const int kz = wray.kz;
      const double ta = (double(a[kz]) - r.origin[kz]) / r.dir[kz];
      const double tb = (double(b[kz]) - r.origin[kz]) / r.dir[kz];
      const double tc = (double(c[kz]) - r.origin[kz]) / r.dir[kz];
      const double lo = std::min({ta, tb, tc}), hi = std::max({ta, tb, tc});
      const double slack = 1e-6 * (std::fabs(lo) + std::fabs(hi));
      ASSERT_TRUE(h.t >= lo - slack && h.t <= hi + slack)
          << key << ": t outside the collinear triangle " << h.prim << " (" << test::describe(r)
          << ", " << test::describe(h) << ", vertex t " << ta << " " << tb << " " << tc << ")";
    }
  }
  std::printf(
      "[   NOTE   ] collinear triangles hit (shear rounding, documented): %zu over all "
      "runs\n",
      collinear_hits);
}

TEST(Stability, DegenerateSingleTriangle) {
  const Runs runs = check_case("degenerate: single triangle");
  for (const auto& [key, run] : runs) {
    // A binary tree's root is the leaf; a wide tree's root is a node holding the one leaf.
    EXPECT_EQ(run.stats.depth, run.stats.width > 2 ? 1u : 0u)
        << key << ": a single triangle is a leaf root, or a wide tree's one node";
    EXPECT_EQ(run.stats.leaves, 1u) << key;
  }
}

TEST(Stability, DegenerateEmptyMesh) {
  const Runs runs = check_case("degenerate: empty mesh");
  for (const auto& [key, run] : runs) {
    if (key.starts_with("auto/")) {
      EXPECT_EQ(run.stats.builder, Builder::Apetrei) << key << ": Auto reports Apetrei";
    }
    EXPECT_EQ(run.stats.nodes, 0u) << key;
    EXPECT_TRUE(run.did.starts_with("empty BVH, no launch")) << key << ": " << run.did;
    for (const Hit& h : run.hits) ASSERT_TRUE(test::same_hit(h, ref::kNoHit)) << key;
  }
}

// --- Bad input -------------------------------------------------------------------------------

TEST(Stability, BadMeshesAreClearErrors) {
  Context& ctx = test::test_context();
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    for (const float bad : {kNaN, kInf, -kInf}) {
      Mesh mesh = scenes::random_soup(50, 1);
      mesh.vertices[17].y = bad;
      const std::string msg = message_of([&] { build(ctx, mesh, options); });
      EXPECT_NE(msg.find("vertex 17"), std::string::npos) << b.name << ": " << msg;
    }
    Mesh mesh = scenes::random_soup(50, 1);
    mesh.triangles[9].z = static_cast<std::uint32_t>(mesh.vertices.size());
    std::string msg = message_of([&] { build(ctx, mesh, options); });
    EXPECT_NE(msg.find("triangle 9"), std::string::npos) << b.name << ": " << msg;
    mesh.triangles[9].z = 0xFFFFFFFFu;
    msg = message_of([&] { build(ctx, mesh, options); });
    EXPECT_NE(msg.find("triangle 9"), std::string::npos) << b.name << ": " << msg;
  }
  // build() copies the mesh to the device while it validates it: a mesh it rejects may be
  // freed at once, as the copy has finished by then (the sanitized suite runs this too).
  for (int round = 0; round < 8; ++round) {
    auto doomed = std::make_unique<Mesh>(scenes::random_soup(20000, 3));
    doomed->vertices.back().x = kNaN;
    EXPECT_FALSE(message_of([&] { build(ctx, *doomed); }).empty());
    doomed.reset();
  }
  // refit with a non-finite vertex or the wrong count.
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    Mesh mesh = scenes::random_soup(500, 2);
    Bvh bvh = build(ctx, mesh, options);
    std::vector<glm::vec3> moved = mesh.vertices;
    moved[123].z = kNaN;
    EXPECT_NE(message_of([&] { refit(ctx, bvh, moved); }).find("vertex 123"), std::string::npos)
        << b.name;
    moved.pop_back();
    EXPECT_NE(message_of([&] { refit(ctx, bvh, moved); }).find("vertices"), std::string::npos)
        << b.name;
    // refit() too copies the vertices while it checks them: rejected ones may be freed at once.
    for (int round = 0; round < 4; ++round) {
      auto doomed = std::make_unique<std::vector<glm::vec3>>(mesh.vertices);
      (*doomed)[7].x = kInf;
      EXPECT_NE(message_of([&] { refit(ctx, bvh, *doomed); }).find("vertex 7"), std::string::npos)
          << b.name;
      doomed.reset();
    }
    // The BVH is untouched and still answers as the oracle.
    const std::vector<Ray> rays = test::mixed_rays(mesh, {0.5f, 0.5f, 3.0f}, 231, 300);
    const std::vector<Hit> want = ref::trace_brute(mesh, rays);
    const std::vector<Hit> got = trace(ctx, bvh, rays);
    for (std::size_t i = 0; i < rays.size(); ++i) {
      ASSERT_TRUE(test::same_hit(got[i], want[i])) << b.name << " ray " << i;
    }
  }
}

// Rays with a NaN anywhere, an infinite origin or direction, a zero direction or tmin > tmax
// miss (documented in clbvh.hpp, Ray), for every builder and traversal, mixed among good rays.
TEST(Stability, BadRaysMissAsDocumented) {
  const Mesh mesh = scenes::icosphere(3);
  std::vector<Ray> rays;
  const Ray good{{0, 0, 3}, 0, {0, 0, -1}, kInf};
  for (int k = 0; k < 8; ++k) {
    for (const float bad : {kNaN, -kNaN}) {
      float f[8] = {good.origin.x, good.origin.y, good.origin.z, good.tmin,
                    good.dir.x,    good.dir.y,    good.dir.z,    good.tmax};
      f[k] = bad;
      rays.push_back({{f[0], f[1], f[2]}, f[3], {f[4], f[5], f[6]}, f[7]});
      rays.push_back(good);
    }
  }
  for (int k = 0; k < 3; ++k) {
    for (const float inf : {kInf, -kInf}) {
      Ray r = good;
      r.origin[k] = inf;
      rays.push_back(r);
      r = good;
      r.dir[k] = inf;
      rays.push_back(r);
    }
  }
  rays.push_back({{0, 0, 3}, 0, {0, 0, 0}, kInf});
  rays.push_back({{0, 0, 3}, 0, {-0.0f, -0.0f, -0.0f}, kInf});
  rays.push_back({{0, 0, 3}, 2.5f, {0, 0, -1}, 2.0f});
  rays.push_back({{0, 0, 3}, 1.0f, {0, 0, -1}, std::nextafter(1.0f, 0.0f)});
  rays.push_back({{0, 0, 3}, kInf, {0, 0, -1}, -kInf});
  Context& ctx = test::test_context();
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    const Bvh bvh = build(ctx, mesh, options);
    for (const test::TraversalChoice& t : test::kStabilityTraversals) {
      TraceOptions to;
      t.apply(to);
      const std::vector<Hit> hits = trace(ctx, bvh, rays, to);
      const std::vector<std::uint8_t> any = occluded(ctx, bvh, rays, to);
      for (std::size_t i = 0; i < rays.size(); ++i) {
        const bool bad = ref::is_degenerate(rays[i]);
        EXPECT_EQ(bad, !(rays[i].origin == good.origin && rays[i].dir == good.dir &&
                         rays[i].tmin == good.tmin && rays[i].tmax == good.tmax))
            << test::describe(rays[i]);
        if (bad) {
          EXPECT_TRUE(test::same_hit(hits[i], ref::kNoHit))
              << b.name << "/" << t.name << " " << test::describe(rays[i]);
          EXPECT_EQ(any[i], 0) << b.name << "/" << t.name << " " << test::describe(rays[i]);
        } else {
          EXPECT_TRUE(test::same_hit(hits[i], ref::trace_brute(mesh, rays[i])));
          EXPECT_EQ(any[i], 1);
        }
      }
    }
  }
}

// A mesh larger than the allocation limit (ContextOptions::max_alloc_bytes simulates a small
// device): an Error naming the buffer, before any launch; the context stays usable.
TEST(Stability, MeshBeyondTheAllocationLimitIsAClearError) {
  ContextOptions small;
  small.max_alloc_bytes = 256 * 1024;
  Context context(small);
  const Mesh big = scenes::random_soup(40000, 3);  // 1.4 MB of vertices alone
  const Mesh fits = scenes::random_soup(300, 4);
  const std::vector<Ray> rays = test::mixed_rays(fits, {0.5f, 0.5f, 3.0f}, 232, 300);
  const std::vector<Hit> want = ref::trace_brute(fits, rays);
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    const std::string msg = message_of([&] { build(context, big, options); });
    EXPECT_NE(msg.find("exceeds"), std::string::npos) << b.name << ": " << msg;
    EXPECT_NE(msg.find("bytes"), std::string::npos) << b.name << ": " << msg;
    const Bvh bvh = build(context, fits, options);
    for (const test::TraversalChoice& t : test::kStabilityTraversals) {
      TraceOptions to;
      t.apply(to);
      const std::vector<Hit> got = trace(context, bvh, rays, to);
      for (std::size_t i = 0; i < rays.size(); ++i) {
        ASSERT_TRUE(test::same_hit(got[i], want[i])) << b.name << "/" << t.name << " ray " << i;
      }
    }
  }
  // Too many rays for the limit: the same clear error from trace() and occluded().
  const Bvh bvh = build(context, fits);
  const std::vector<Ray> many(20000, rays[0]);  // 640 kB of rays
  for (const test::TraversalChoice& t : test::kStabilityTraversals) {
    TraceOptions to;
    t.apply(to);
    EXPECT_NE(message_of([&] { trace(context, bvh, many, to); }).find("exceeds"), std::string::npos)
        << t.name;
    EXPECT_NE(message_of([&] { occluded(context, bvh, many, to); }).find("exceeds"),
              std::string::npos)
        << t.name;
  }
  EXPECT_TRUE(test::same_hit(trace(context, bvh, rays)[0], want[0]));
}

// --- Device failures -------------------------------------------------------------------------

// A kernel build failure, injected by a define that breaks one program
// (ContextOptions::build_options is appended to every build; the define renames one kernel to
// a syntax error, so only its file fails): an Error naming the kernel, the file, the error and
// the build log; what does not need that program keeps working on the same Context.
TEST(Stability, KernelBuildFailureNamesTheKernelAndTheContextStaysUsable) {
  const Mesh mesh = scenes::icosphere(2);
  const std::vector<Ray> rays = test::mixed_rays(mesh, {0.5f, 0.5f, 3.0f}, 233, 300);
  const std::vector<Hit> want = ref::trace_brute(mesh, rays);
  auto expect_matches = [&](Context& ctx, const Bvh& bvh, Traversal traversal, const char* what) {
    TraceOptions to;
    to.traversal = traversal;
    const std::vector<Hit> got = trace(ctx, bvh, rays, to);
    const std::vector<std::uint8_t> any = occluded(ctx, bvh, rays, to);
    for (std::size_t i = 0; i < rays.size(); ++i) {
      ASSERT_TRUE(test::same_hit(got[i], want[i])) << what << " ray " << i;
      ASSERT_EQ(any[i], want[i].prim != kMiss ? 1 : 0) << what << " ray " << i;
    }
  };
  // Two programs fail: the stack traversal's and HLBVH's. Apetrei builds and the stackless
  // traversal need neither.
  ContextOptions o;
  o.build_options = "-Dtraverse_stack_closest=( -Dhlbvh_split=(";
  Context broken(o);
  BuildOptions hlbvh;
  hlbvh.builder = Builder::Hlbvh;
  for (int attempt = 0; attempt < 2; ++attempt) {  // a failed build is not cached as good
    const std::string msg = message_of([&] { build(broken, mesh, hlbvh); });
    EXPECT_NE(msg.find("kernels/build/hlbvh_top.cl"), std::string::npos) << msg;
    EXPECT_NE(msg.find("kernel hlbvh_"), std::string::npos) << "names the kernel: " << msg;
    EXPECT_NE(msg.find("CL_BUILD_PROGRAM_FAILURE"), std::string::npos) << msg;
    EXPECT_NE(msg.find("build log"), std::string::npos) << msg;
  }
  BuildOptions apetrei = test::binary();  // a binary tree: trace/stack.cl's kernels
  apetrei.builder = Builder::Apetrei;
  const Bvh bvh = build(broken, mesh, apetrei);
  TraceOptions stack;
  stack.traversal = Traversal::Stack;
  stack.packets = Packets::Off;  // the one-ray kernels (the packet ones are a program of their own)
  const std::string msg = message_of([&] { trace(broken, bvh, rays, stack); });
  EXPECT_NE(msg.find("kernel traverse_stack_closest"), std::string::npos) << msg;
  EXPECT_NE(msg.find("kernels/trace/stack.cl"), std::string::npos) << msg;
  EXPECT_NE(msg.find("CL_BUILD_PROGRAM_FAILURE"), std::string::npos) << msg;
  EXPECT_NE(msg.find("build log"), std::string::npos) << msg;
  const std::string any_msg = message_of([&] { occluded(broken, bvh, rays, stack); });
  EXPECT_NE(any_msg.find("kernel traverse_stack_any"), std::string::npos) << any_msg;
  expect_matches(broken, bvh, Traversal::Stackless, "stackless beside two broken programs");
  // The process-wide context is untouched.
  expect_matches(test::test_context(), build(test::test_context(), mesh, hlbvh), Traversal::Stack,
                 "another context");
}

// Absurd work-group sizes: an Error naming the option and the device's limit, and the same
// Context builds and traces correctly afterwards.
TEST(Stability, AbsurdWorkGroupSizesAreClearErrorsAndTheContextStaysUsable) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::icosphere(2);
  const std::vector<Ray> rays = test::mixed_rays(mesh, {0.5f, 0.5f, 3.0f}, 234, 300);
  const std::vector<Hit> want = ref::trace_brute(mesh, rays);
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    options.local_size = std::size_t{1} << 30;
    const std::string msg = message_of([&] { build(ctx, mesh, options); });
    EXPECT_NE(msg.find("BuildOptions::local_size"), std::string::npos) << b.name << ": " << msg;
    EXPECT_NE(msg.find("CL_DEVICE_MAX_WORK_GROUP_SIZE"), std::string::npos)
        << b.name << ": names the limit: " << msg;
  }
  BuildOptions fine;
  const Bvh bvh = build(ctx, mesh, fine);
  for (const test::TraversalChoice& t : test::kStabilityTraversals) {
    TraceOptions to;
    t.apply(to);
    to.local_size = std::size_t{1} << 30;
    for (const bool any : {false, true}) {
      const std::string msg = message_of([&] {
        if (any) {
          occluded(ctx, bvh, rays, to);
        } else {
          trace(ctx, bvh, rays, to);
        }
      });
      EXPECT_NE(msg.find("TraceOptions::local_size"), std::string::npos) << t.name << ": " << msg;
      EXPECT_NE(msg.find("CL_DEVICE_MAX_WORK_GROUP_SIZE"), std::string::npos)
          << t.name << ": names the limit: " << msg;
    }
    to.local_size = 0;
    const std::vector<Hit> got = trace(ctx, bvh, rays, to);
    for (std::size_t i = 0; i < rays.size(); ++i) {
      ASSERT_TRUE(test::same_hit(got[i], want[i])) << t.name << " after the failures, ray " << i;
    }
  }
}

// Odd work-group sizes for the build kernels (3 and 100: not powers of two, not dividing the
// item count) give the same tree as the default for every builder.
TEST(Stability, OddBuildWorkGroupSizesGiveTheSameTree) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::dense_object_in_room(2, 100.0f);
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    BuildOptions options;
    b.apply(options);
    const Bvh reference = build(ctx, mesh, options);
    const test::HostTree want = test::download(ctx, reference);
    for (const std::size_t local : {3u, 100u}) {
      options.local_size = local;
      const Bvh bvh = build(ctx, mesh, options);
      const test::HostTree got = test::download(ctx, bvh);
      EXPECT_EQ(test::check_tree(mesh, got, false), "") << b.name << " local " << local;
      EXPECT_EQ(got.order, want.order) << b.name << " local " << local;
      EXPECT_DOUBLE_EQ(bvh.stats().sah_cost, reference.stats().sah_cost)
          << b.name << " local " << local;
      EXPECT_EQ(bvh.stats().depth, reference.stats().depth) << b.name << " local " << local;
    }
  }
}

// --- Refit stress ------------------------------------------------------------------------------

// Large deformations (test::refit_deformations: a sphere stretched and twisted, a triangle soup
// exploded, every triangle moved rigidly by up to the scene's size): refit keeps every answer
// exact, and its SAH cost degrades against a rebuild of the moved mesh (Lauterbach et al.
// 2006, "RT-DEFORM": rebuild when the SAH of the refitted tree, a surface-area measure, grows
// too far above a fresh tree's). The ratios and the rays at which a rebuild pays off are in
// `clbvh bench --stability` (benchmarks/README.md).
TEST(Stability, RefitAfterLargeDeformationsStaysExact) {
  Context& ctx = test::test_context();
  std::map<std::string, double> explode_ratio;
  for (const test::Deformation& d : test::refit_deformations()) {
    const std::vector<Ray> rays = test::mixed_rays(d.moved, {0.5f, 1.5f, 4.0f}, 236, 600);
    const std::vector<Hit> want = ref::trace_brute(d.moved, rays);
    for (const test::BuilderChoice& b : test::kStabilityBuilders) {
      BuildOptions options;
      b.apply(options);
      Bvh bvh = build(ctx, d.original, options);
      refit(ctx, bvh, d.moved.vertices);
      const test::HostTree tree = test::download(ctx, bvh);
      ASSERT_EQ(test::check_tree(d.moved, tree, false), "") << b.name << " " << d.name;
      const Bvh fresh = build(ctx, d.moved, options);
      const double ratio = bvh.stats().sah_cost / fresh.stats().sah_cost;
      if (d.name == "soup exploded 1") explode_ratio[b.name] = ratio;
      std::printf("[   NOTE   ] refit %-8s %-20s SAH %8.2f, rebuilt %8.2f, ratio %.3f\n", b.name,
                  d.name.c_str(), bvh.stats().sah_cost, fresh.stats().sah_cost, ratio);
      for (const test::TraversalChoice& t : test::kStabilityTraversals) {
        TraceOptions to;
        t.apply(to);
        const std::vector<Hit> got = trace(ctx, bvh, rays, to);
        const std::vector<std::uint8_t> any = occluded(ctx, bvh, rays, to);
        std::size_t wrong = 0, any_wrong = 0;
        for (std::size_t i = 0; i < rays.size(); ++i) {
          wrong += !test::same_hit(got[i], want[i]);
          any_wrong += any[i] != (want[i].prim != kMiss ? 1 : 0);
        }
        EXPECT_EQ(wrong, 0u) << b.name << " " << d.name << " " << t.name;
        EXPECT_EQ(any_wrong, 0u) << b.name << " " << d.name << " " << t.name;
      }
    }
  }
  for (const test::BuilderChoice& b : test::kStabilityBuilders) {
    EXPECT_GT(explode_ratio[b.name], 2.0) << b.name << ": an exploded soup degrades the refit tree";
  }
}

}  // namespace
}  // namespace clbvh
