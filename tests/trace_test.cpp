// trace() and occluded() against the brute-force oracle (lib/oracle.hpp), ray by ray.
//
// The kernels repeat the oracle's watertight test operation for operation (contraction off,
// correctly rounded division), so a hit must agree exactly: the same prim and the same bits of
// t, u and v. occluded() must say 1 exactly where the oracle's closest hit is not a miss. Trees
// are built with one primitive per leaf and with the default SAH collapse.
#include "lib/trace.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <glm/vec3.hpp>
#include <initializer_list>
#include <limits>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "host/bvh_impl.hpp"
#include "lib/oracle.hpp"
#include "lib/random.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/test_context.hpp"

namespace clbvh {
namespace {

// The ray sets and hit comparison are shared with the other traversal tests
// (tests/support/rays.hpp).
using test::add_aimed_rays;
using test::add_axis_rays;
using test::add_camera_rays;
using test::add_random_rays;
using test::bits;
using test::bounds_of;
using test::describe;
using test::double_precision_weight;
using test::kInf;
using test::kNaN;
using test::RayMaker;
using test::same_hit;

// The standard mix: camera rays, random rays, aimed rays, axis-parallel rays (102960).
std::vector<Ray> standard_rays(const Mesh& mesh, glm::vec3 eye, glm::vec3 target,
                               std::uint32_t seed) {
  const Aabb box = bounds_of(mesh);
  RayMaker rm(seed);
  std::vector<Ray> rays;
  add_camera_rays(rays, eye, target, 256, 160, 0.8f);  // 40960
  add_random_rays(rays, rm, box, 25000);
  add_aimed_rays(rays, rm, mesh, box, 25000);
  add_axis_rays(rays, rm, box, 12000);
  return rays;
}

// --- Comparison with the oracle ------------------------------------------------------------

// Expects hits == expected bit for bit. Reports the first few differences (with each hit's
// double-precision barycentric weight, to tell rounding from culling) and the count.
void expect_hits(const std::vector<Hit>& hits, const std::vector<Hit>& expected,
                 std::span<const Ray> rays, const Mesh& mesh, const std::string& what) {
  ASSERT_EQ(hits.size(), expected.size()) << what;
  std::size_t wrong = 0;
  for (std::size_t i = 0; i < hits.size(); ++i) {
    if (same_hit(hits[i], expected[i])) continue;
    if (++wrong <= 5) {
      std::string weights;
      for (const Hit* h : {&hits[i], &expected[i]}) {
        if (h->prim != kMiss) {
          weights += " w(" + std::to_string(h->prim) +
                     ")=" + std::to_string(double_precision_weight(mesh, rays[i], h->prim));
        }
      }
      ADD_FAILURE() << what << ": ray " << i << " " << describe(rays[i]) << "\n  got      "
                    << describe(hits[i]) << "\n  expected " << describe(expected[i])
                    << "\n  double-precision weights:" << weights;
    }
  }
  EXPECT_EQ(wrong, 0u) << what << ": " << wrong << " of " << hits.size()
                       << " rays differ from the oracle";
}

// Expects occluded[i] == (expected[i] is a hit).
void expect_occluded(const std::vector<std::uint8_t>& occluded, const std::vector<Hit>& expected,
                     std::span<const Ray> rays, const Mesh& /*mesh*/, const std::string& what) {
  ASSERT_EQ(occluded.size(), expected.size()) << what;
  std::size_t wrong = 0;
  for (std::size_t i = 0; i < occluded.size(); ++i) {
    const std::uint8_t want = expected[i].prim != kMiss ? 1 : 0;
    if (occluded[i] == want) continue;
    if (++wrong <= 5) {
      ADD_FAILURE() << what << ": ray " << i << " " << describe(rays[i]) << " occluded "
                    << int{occluded[i]} << ", oracle " << describe(expected[i]);
    }
  }
  EXPECT_EQ(wrong, 0u) << what << ": " << wrong << " of " << occluded.size()
                       << " rays differ from the oracle";
}

// Builds `mesh` with one primitive per leaf and with the default collapse, and checks trace()
// and occluded() against `expected` (the oracle's hits of `rays`).
void check_builds(const Mesh& mesh, std::span<const Ray> rays, const std::vector<Hit>& expected,
                  const std::string& what, bool closest = true, bool any = true,
                  BuildOptions base = {}) {
  Context& ctx = test::test_context();
  for (const unsigned leaf : {1u, 4u}) {
    BuildOptions options = base;
    options.max_leaf_size = leaf;
    const Bvh bvh = build(ctx, mesh, options);
    const std::string label = what + " (max_leaf_size " + std::to_string(leaf) + ", depth " +
                              std::to_string(bvh.stats().depth) + ")";
    if (closest) expect_hits(trace(ctx, bvh, rays), expected, rays, mesh, label);
    if (any) expect_occluded(occluded(ctx, bvh, rays), expected, rays, mesh, label);
  }
}

// A scene with its rays and the oracle's answers, computed once per test process.
struct Case {
  Mesh mesh;
  std::vector<Ray> rays;
  std::vector<Hit> expected;
};

const Case& scene_case(const std::string& name) {
  static std::map<std::string, Case> cases;
  auto it = cases.find(name);
  if (it != cases.end()) return it->second;
  Case c;
  if (name == "icosphere") {
    c.mesh = scenes::icosphere(4);  // 5120 triangles
    c.rays = standard_rays(c.mesh, {0.5f, 1.0f, 3.0f}, {0, 0, 0}, 1);
  } else if (name == "random_soup") {
    c.mesh = scenes::random_soup(3000, 7);
    c.rays = standard_rays(c.mesh, {0.5f, 0.7f, -1.5f}, {0.5f, 0.5f, 0.5f}, 2);
  } else if (name == "closed_room") {
    c.mesh = scenes::closed_room(12);  // 1728 triangles
    c.rays = standard_rays(c.mesh, {0.3f, 0.2f, 0.6f}, {-0.5f, -0.3f, -1.0f}, 3);
  } else {
    c.mesh = scenes::dense_object_in_room(3);  // 1280 + 12 triangles
    c.rays = standard_rays(c.mesh, {0.0f, 0.005f, 0.05f}, {0, 0, 0}, 4);
  }
  c.expected = ref::trace_brute(c.mesh, c.rays);
  return cases.emplace(name, std::move(c)).first->second;
}

void check_scene(const std::string& name, bool closest, bool any) {
  const Case& c = scene_case(name);
  std::size_t hits = 0;
  for (const Hit& h : c.expected) hits += h.prim != kMiss;
  ASSERT_GT(hits, c.rays.size() / 4) << name << ": too few rays hit to test anything";
  check_builds(c.mesh, c.rays, c.expected, name, closest, any);
}

TEST(Trace, MatchesOracleOnIcosphere) { check_scene("icosphere", true, false); }
TEST(Trace, MatchesOracleOnRandomSoup) { check_scene("random_soup", true, false); }
TEST(Trace, MatchesOracleOnClosedRoom) { check_scene("closed_room", true, false); }
TEST(Trace, MatchesOracleOnDenseObjectInRoom) { check_scene("dense_object_in_room", true, false); }
TEST(Occluded, MatchesOracleOnIcosphere) { check_scene("icosphere", false, true); }
TEST(Occluded, MatchesOracleOnRandomSoup) { check_scene("random_soup", false, true); }
TEST(Occluded, MatchesOracleOnClosedRoom) { check_scene("closed_room", false, true); }
TEST(Occluded, MatchesOracleOnDenseObjectInRoom) {
  check_scene("dense_object_in_room", false, true);
}

// --- Watertightness (Woop, Benthin & Wald 2013, "Watertight Ray/Triangle Intersection") ----

// From points inside a closed mesh, rays aimed exactly at every vertex and at every edge
// midpoint must all hit (closest and any), and agree with the oracle.
void check_watertight(const Mesh& mesh, const std::vector<glm::vec3>& inside,
                      const std::string& what) {
  std::vector<glm::vec3> targets = mesh.vertices;
  for (const glm::uvec3& t : mesh.triangles) {
    const glm::vec3 v[3] = {mesh.vertices[t.x], mesh.vertices[t.y], mesh.vertices[t.z]};
    for (int e = 0; e < 3; ++e) targets.push_back((v[e] + v[(e + 1) % 3]) * 0.5f);
  }
  std::vector<Ray> rays;
  for (const glm::vec3& o : inside) {
    for (const glm::vec3& p : targets) rays.push_back({o, 0.0f, p - o, kInf});
  }
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  std::size_t oracle_misses = 0;
  for (const Hit& h : expected) oracle_misses += h.prim == kMiss;
  ASSERT_EQ(oracle_misses, 0u) << what << ": the oracle itself has holes";

  Context& ctx = test::test_context();
  for (const unsigned leaf : {1u, 4u}) {
    BuildOptions options;
    options.max_leaf_size = leaf;
    const Bvh bvh = build(ctx, mesh, options);
    const std::string label = what + " (max_leaf_size " + std::to_string(leaf) + ")";
    const std::vector<Hit> hits = trace(ctx, bvh, rays);
    const std::vector<std::uint8_t> occ = occluded(ctx, bvh, rays);
    std::size_t holes = 0, any_holes = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      holes += hits[i].prim == kMiss;
      any_holes += occ[i] == 0;
    }
    EXPECT_EQ(holes, 0u) << label << ": closest-hit rays escaped";
    EXPECT_EQ(any_holes, 0u) << label << ": any-hit rays escaped";
    expect_hits(hits, expected, rays, mesh, label);
  }
}

TEST(Trace, WatertightIcosphere) {
  check_watertight(scenes::icosphere(3),
                   {{0, 0, 0}, {0.3f, -0.2f, 0.1f}, {-0.55f, 0.4f, 0.25f}, {0.0f, 0.0f, 0.9f}},
                   "icosphere(3)");
}

TEST(Trace, WatertightClosedRoom) {
  // Lattice points (the walls' own grid) and off-lattice points: rays along -0/+0 components.
  check_watertight(scenes::closed_room(8),
                   {{0, 0, 0}, {0.25f, 0.5f, -0.75f}, {0.1f, -0.33f, 0.7f}, {-0.999f, 0.5f, 0.5f}},
                   "closed_room(8)");
}

// --- Small trees and degenerate rays -------------------------------------------------------

Mesh triangles(std::initializer_list<std::array<glm::vec3, 3>> list) {
  Mesh mesh;
  for (const auto& t : list) {
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), t.begin(), t.end());
    mesh.triangles.emplace_back(base, base + 1, base + 2);
  }
  return mesh;
}

std::vector<Ray> rays_towards(const Mesh& mesh, std::uint32_t seed, std::size_t count) {
  RayMaker rm(seed);
  std::vector<Ray> rays;
  const Aabb box = bounds_of(mesh);
  add_aimed_rays(rays, rm, mesh, box, count);
  add_random_rays(rays, rm, box, count);
  add_axis_rays(rays, rm, box, count);
  return rays;
}

TEST(Trace, EmptyBvhMissesEverything) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, Mesh{});
  const std::vector<Ray> rays = {{{0, 0, 0}, 0, {0, 0, 1}, kInf}, {{1, 2, 3}, 0, {-1, 0, 0}, 5}};
  std::vector<TraversalCounters> counters;
  TraceOptions options;
  options.counters = &counters;
  const std::vector<Hit> hits = trace(ctx, bvh, rays, options);
  ASSERT_EQ(hits.size(), rays.size());
  for (const Hit& h : hits) EXPECT_TRUE(same_hit(h, ref::kNoHit)) << describe(h);
  EXPECT_EQ(occluded(ctx, bvh, rays), std::vector<std::uint8_t>(rays.size(), 0));
  ASSERT_EQ(counters.size(), rays.size());
  EXPECT_EQ(counters[0].node_visits, 0u);
}

TEST(Trace, EmptyRaySpanGivesEmptyResult) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, scenes::icosphere(1));
  EXPECT_TRUE(trace(ctx, bvh, {}).empty());
  EXPECT_TRUE(occluded(ctx, bvh, {}).empty());
}

TEST(Trace, IntoCallerMemoryMatchesTheReturnedVectors) {
  Context& ctx = test::test_context();
  const Mesh mesh = scenes::random_soup(2000, 5);
  const Bvh bvh = build(ctx, mesh);
  std::vector<Ray> rays;
  for (int i = 0; i < 300; ++i) {
    const float x = static_cast<float>(i % 20) / 20.0f;
    const float y = static_cast<float>(i / 20) / 15.0f;
    rays.push_back({{x, y, -1.0f}, 0.0f, {0.01f, -0.02f, 1.0f}, kInf});
  }
  for (const Traversal traversal : {Traversal::Stack, Traversal::Stackless}) {
    TraceOptions options;
    options.traversal = traversal;
    // Stale contents are overwritten, misses included.
    std::vector<Hit> hits(rays.size(), Hit{1.0f, 2.0f, 3.0f, 4u});
    trace_into(ctx, bvh, rays, hits, options);
    const std::vector<Hit> expected = trace(ctx, bvh, rays, options);
    std::size_t hit_count = 0;
    for (std::size_t i = 0; i < rays.size(); ++i) {
      EXPECT_TRUE(same_hit(hits[i], expected[i])) << i << ": " << describe(hits[i]);
      hit_count += expected[i].prim != kMiss;
    }
    EXPECT_GT(hit_count, 0u);
    EXPECT_LT(hit_count, rays.size());
    std::vector<std::uint8_t> flags(rays.size(), 7);
    occluded_into(ctx, bvh, rays, flags, options);
    EXPECT_EQ(flags, occluded(ctx, bvh, rays, options));
  }
  std::vector<Hit> short_hits(rays.size() - 1);
  try {
    trace_into(ctx, bvh, rays, short_hits);
    ADD_FAILURE() << "no Error for a short output span";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("one per ray"), std::string::npos) << e.what();
  }
  std::vector<std::uint8_t> long_flags(rays.size() + 1);
  EXPECT_THROW(occluded_into(ctx, bvh, rays, long_flags), Error);
}

TEST(Trace, OneTriangle) {
  const Mesh mesh = triangles({{glm::vec3(0, 0, 0), glm::vec3(1, 0, 0), glm::vec3(0, 1, 0)}});
  const std::vector<Ray> rays = rays_towards(mesh, 11, 2000);
  check_builds(mesh, rays, ref::trace_brute(mesh, rays), "one triangle");
  const Bvh bvh = build(test::test_context(), mesh, test::binary());
  EXPECT_GT(bvh.impl().info.root_count, 0u) << "a single triangle is a binary tree's leaf root";
  // A wide tree's root is a node: one node holding the one leaf.
  BuildOptions wide;
  wide.width = 4;
  const Bvh w = build(test::test_context(), mesh, wide);
  EXPECT_EQ(w.stats().width, 4u);
  EXPECT_EQ(w.stats().nodes, 1u);
  EXPECT_EQ(w.stats().leaves, 1u);
  EXPECT_EQ(w.stats().depth, 1u);
}

TEST(Trace, TwoTriangles) {
  // Two triangles, one behind the other, and two sharing an edge.
  const Mesh stacked = triangles({{glm::vec3(0, 0, 0), glm::vec3(1, 0, 0), glm::vec3(0, 1, 0)},
                                  {glm::vec3(0, 0, 1), glm::vec3(1, 0, 1), glm::vec3(0, 1, 1)}});
  std::vector<Ray> rays = rays_towards(stacked, 12, 2000);
  check_builds(stacked, rays, ref::trace_brute(stacked, rays), "two stacked triangles");
  const Mesh quad = triangles({{glm::vec3(0, 0, 0), glm::vec3(1, 0, 0), glm::vec3(1, 1, 0)},
                               {glm::vec3(0, 0, 0), glm::vec3(1, 1, 0), glm::vec3(0, 1, 0)}});
  rays = rays_towards(quad, 13, 2000);
  check_builds(quad, rays, ref::trace_brute(quad, rays), "two triangles sharing an edge");
}

TEST(Trace, CoincidentTrianglesTieToSmallerIndex) {
  // The same triangle five times: every hit is a tie at equal t, won by index 0 whichever leaf
  // order the build chose.
  const std::array<glm::vec3, 3> tri = {glm::vec3(0, 0, 0), glm::vec3(1, 0, 0), glm::vec3(0, 1, 0)};
  const Mesh mesh = triangles({tri, tri, tri, tri, tri});
  const std::vector<Ray> rays = rays_towards(mesh, 14, 2000);
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  for (const Hit& h : expected) ASSERT_TRUE(h.prim == kMiss || h.prim == 0);
  check_builds(mesh, rays, expected, "coincident triangles");
}

TEST(Trace, DegenerateRaysMiss) {
  const Mesh mesh = scenes::icosphere(2);
  std::vector<Ray> rays;
  const Ray good{{0, 0, 3}, 0, {0, 0, -1}, kInf};  // hits the sphere
  rays.push_back(good);
  for (int k = 0; k < 8; ++k) {
    float fields[8] = {good.origin.x, good.origin.y, good.origin.z, good.tmin,
                       good.dir.x,    good.dir.y,    good.dir.z,    good.tmax};
    fields[k] = kNaN;
    rays.push_back({{fields[0], fields[1], fields[2]},
                    fields[3],
                    {fields[4], fields[5], fields[6]},
                    fields[7]});
  }
  for (int k = 0; k < 3; ++k) {
    Ray r = good;
    r.origin[k] = kInf;
    rays.push_back(r);
    r = good;
    r.dir[k] = -kInf;
    rays.push_back(r);
  }
  rays.push_back({{0, 0, 3}, 0, {0, 0, 0}, kInf});
  rays.push_back({{0, 0, 3}, 0, {-0.0f, 0.0f, -0.0f}, kInf});
  rays.push_back({{0, 0, 3}, 2.5f, {0, 0, -1}, 2.0f});  // tmin > tmax
  rays.push_back({{0, 0, 3}, kInf, {0, 0, -1}, -kInf});
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, mesh);
  const std::vector<Hit> hits = trace(ctx, bvh, rays);
  const std::vector<std::uint8_t> occ = occluded(ctx, bvh, rays);
  EXPECT_NE(hits[0].prim, kMiss);
  EXPECT_EQ(occ[0], 1);
  for (std::size_t i = 1; i < rays.size(); ++i) {
    EXPECT_TRUE(same_hit(hits[i], ref::kNoHit)) << describe(rays[i]) << " " << describe(hits[i]);
    EXPECT_EQ(occ[i], 0) << describe(rays[i]);
    EXPECT_TRUE(ref::is_degenerate(rays[i])) << describe(rays[i]);
  }
}

TEST(Trace, InfiniteAndPointIntervals) {
  // tmin = -inf reaches behind the origin; tmin == tmax picks a single distance.
  const Mesh mesh = scenes::icosphere(2);
  std::vector<Ray> rays = {{{0, 0, 3}, -kInf, {0, 0, 1}, kInf},
                           {{0, 0, 3}, -kInf, {0, 0, 1}, -1.0f},
                           {{0, 0, 3}, 1.0f, {0, 0, -1}, 1.0f},
                           {{0, 0, 3}, kInf, {0, 0, -1}, kInf}};
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  EXPECT_NE(expected[0].prim, kMiss);
  check_builds(mesh, rays, expected, "infinite intervals");
}

// Rays running exactly along triangle edges: from a vertex, through the whole edge, and from
// outside the mesh.
TEST(Trace, GrazingRaysAlongEdges) {
  for (const Mesh& mesh : {scenes::closed_room(6), scenes::icosphere(2)}) {
    std::vector<Ray> rays;
    for (const glm::uvec3& t : mesh.triangles) {
      const glm::vec3 v[3] = {mesh.vertices[t.x], mesh.vertices[t.y], mesh.vertices[t.z]};
      for (int e = 0; e < 3; ++e) {
        const glm::vec3 a = v[e];
        const glm::vec3 b = v[(e + 1) % 3];
        rays.push_back({a, 0.0f, b - a, kInf});
        rays.push_back({a, -1.0f, b - a, 2.0f});
        rays.push_back({a - (b - a), 0.0f, b - a, kInf});
      }
    }
    const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
    check_builds(mesh, rays, expected,
                 "grazing rays (" + std::to_string(mesh.triangles.size()) + " triangles)");
  }
}

// Rays starting on a surface with tmin = 0 (the self-intersection case): whether they hit their
// own triangle at t ~ 0 is up to rounding, but it must be exactly as the oracle says.
TEST(Trace, RaysStartingOnSurfaces) {
  for (const Mesh& mesh :
       {scenes::closed_room(6), scenes::icosphere(3), scenes::random_soup(500, 5)}) {
    RayMaker rm(21);
    std::vector<Ray> rays;
    for (std::size_t i = 0; i < 20000; ++i) {
      const glm::vec3 o = i % 4 == 0 ? mesh.vertices[rm.index(mesh.vertices.size())]
                                     : rm.on_triangle(mesh, rm.index(mesh.triangles.size()));
      rays.push_back({o, 0.0f, rm.direction(), kInf});
    }
    const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
    check_builds(mesh, rays, expected,
                 "rays from surfaces (" + std::to_string(mesh.triangles.size()) + " triangles)");
  }
}

// Cases found while bringing the kernels up, kept with their exact numbers.
TEST(Trace, BadCases) {
  struct BadCase {
    const char* what;
    Mesh mesh;
    Ray ray;
  };
  const BadCase cases[] = {
      // A ray from the centre through a vertex: every triangle around it is hit at the same t,
      // the tie goes to prim 480, whose box is entered 1 ulp later than 736's hit. Culled
      // against the exact closest hit, the kernel answered 736 (the box slack fixed it).
      {"tie at a shared vertex",
       scenes::icosphere(3),
       {{0, 0, 0}, 0.0f, {-0x1.0d2cap-1f, -0x1.b3888p-1f, 0.0f}, kInf}},
      // A ray in the plane of a wall with tmin < 0, hitting the perpendicular wall behind its
      // origin at t = -1 + 1 ulp: the far-plane reciprocal padded in magnitude moved that
      // negative far distance down and culled the box (inv_back fixed it).
      {"far plane behind the origin",
       scenes::closed_room(6),
       {{-1.0f, -0x1.555556p-1f, -0x1.555556p-1f}, -1.0f, {0.0f, 0.0f, 0x1.555556p-2f}, 2.0f}},
  };
  for (const BadCase& c : cases) {
    const std::vector<Ray> rays = {c.ray};
    const std::vector<Hit> expected = ref::trace_brute(c.mesh, rays);
    ASSERT_NE(expected[0].prim, kMiss) << c.what;
    check_builds(c.mesh, rays, expected, c.what);
  }
}

// A small triangle far from the ray: two edge functions used to round to exactly 0 (nearly
// equal products) and the float test reported a hit at a vertex the ray misses by ~1e5
// triangle sizes. The exact-sign recompute (difference_of_products) removed it; kept with its
// numbers.
TEST(Trace, SmallFarTriangleIsNoFalseHit) {
  const Mesh mesh = scenes::dense_object_in_room(3);
  const std::vector<Ray> rays = {{{0x1.6d8a18p+10f, 0x1.cb96p+8f, -0x1.d9aa2ap+9f},
                                  0.0f,
                                  {-0x1.5fefd8p-2f, 0x1.02fca8p-1f, 0x1.55dfcp-1f},
                                  kInf}};
  const Hit oracle = ref::trace_brute(mesh, rays[0]);
  EXPECT_TRUE(same_hit(oracle, ref::kNoHit)) << "the oracle hit is " << describe(oracle);
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, mesh);
  EXPECT_TRUE(same_hit(trace(ctx, bvh, rays)[0], ref::kNoHit));
  EXPECT_EQ(occluded(ctx, bvh, rays)[0], 0);
}

// --- Scale extremes ------------------------------------------------------------------------

TEST(Trace, HugeCoordinates) {
  // A teapot in a stadium, and a sphere far from the origin.
  const Mesh stadium = scenes::dense_object_in_room(2, 1e6f);
  std::vector<Ray> rays = standard_rays(stadium, {0, 0.005f, 0.05f}, {0, 0, 0}, 31);
  rays.resize(30000);
  RayMaker rm(32);
  add_aimed_rays(rays, rm, stadium, bounds_of(stadium), 10000);
  check_builds(stadium, rays, ref::trace_brute(stadium, rays), "dense_object_in_room(2, 1e6)");

  const Mesh far = scenes::icosphere(2, glm::vec3(3e15f, -2e15f, 1e15f), 1e15f);
  rays = standard_rays(far, {3e15f, -2e15f, 5e15f}, {3e15f, -2e15f, 1e15f}, 33);
  rays.resize(30000);
  check_builds(far, rays, ref::trace_brute(far, rays), "icosphere radius 1e15");
}

// The float test needs its intermediate products to stay normal: the scaled distance T is a
// product of an edge function (a squared length) and a distance, so with unit directions a
// scene below ~1e-12 underflows T to 0 and every hit to t = 0 (a tie the oracle resolves by
// index over all triangles, while the BVH culls the farther ones). 1e-9 with unit directions,
// and 1e-15 with directions of the scene's size, stay clear of that.
TEST(Trace, TinyCoordinates) {
  const Mesh small = scenes::icosphere(2, glm::vec3(1e-9f, 0.0f, -2e-9f), 1e-9f);
  std::vector<Ray> rays = standard_rays(small, {1e-9f, 0, 2e-9f}, {1e-9f, 0, -2e-9f}, 41);
  rays.resize(30000);
  check_builds(small, rays, ref::trace_brute(small, rays), "icosphere radius 1e-9");

  const Mesh tiny = scenes::icosphere(2, glm::vec3(1e-15f, 0.0f, -2e-15f), 1e-15f);
  RayMaker rm(42);
  rays.clear();
  add_aimed_rays(rays, rm, tiny, bounds_of(tiny), 20000);
  check_builds(tiny, rays, ref::trace_brute(tiny, rays), "icosphere radius 1e-15");
}

// --- Deep trees ----------------------------------------------------------------------------

// A chain of Morton codes with one bit each: along each axis `copies` coincident triangles at
// cell 2^j (j = 0..20 of 2^21 cells), a group of coincident triangles at cell 0 and one at the
// far corner. With 63-bit codes every bit position splits off one chain element, so the tree
// is about 63 + log2(group) internal levels deep, deeper than the default stack of 64. Each
// triangle lies in the half y + z <= 0 of its box (relative to its centroid), so a ray through
// the other half of the boxes hits none.
Mesh deep_chain(std::uint32_t group, int copies = 1) {
  Mesh mesh;
  const float s = 0.25f;
  auto add = [&](glm::vec3 c) {
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.push_back(c + glm::vec3(-s, -s, 0.0f));
    mesh.vertices.push_back(c + glm::vec3(s, -s, s));
    mesh.vertices.push_back(c + glm::vec3(0.0f, s, -s));
    mesh.triangles.emplace_back(base, base + 1, base + 2);
  };
  const glm::vec3 origin(0.25f);
  for (std::uint32_t i = 0; i < group; ++i) add(origin);
  for (int axis = 0; axis < 3; ++axis) {
    for (int j = 0; j <= 20; ++j) {
      glm::vec3 c = origin;
      c[axis] = std::ldexp(1.0f, j) + 0.5f;
      for (int k = 0; k < copies; ++k) add(c);
    }
  }
  add(glm::vec3(std::ldexp(1.0f, 21) + 0.25f));
  return mesh;
}

TEST(Trace, DeepTreeGetsALargerStack) {
  const Mesh mesh = deep_chain(256);
  // Binary trees: more than 64 levels (deep wide trees: WideTrace.DeepTrees).
  BuildOptions options = test::binary();
  options.morton_bits = MortonBits::Bits63;
  Context& ctx = test::test_context();
  {
    BuildOptions leaf1 = options;
    leaf1.max_leaf_size = 1;
    const Bvh bvh = build(ctx, mesh, leaf1);
    ASSERT_GT(bvh.stats().depth, 64u) << "the scene should build a tree deeper than 64 levels";
    EXPECT_GT(detail::stack_size_for_depth(bvh.impl().info.depth), 64u);
  }
  RayMaker rm(51);
  std::vector<Ray> rays;
  add_aimed_rays(rays, rm, mesh, bounds_of(mesh), 20000);
  // Rays along the chain axes, from beyond the far end, so they pass every triangle's box.
  for (int axis = 0; axis < 3; ++axis) {
    for (int i = 0; i < 200; ++i) {
      glm::vec3 o(0.25f + rm.uniform(-0.2f, 0.2f), 0.25f + rm.uniform(-0.2f, 0.2f),
                  0.25f + rm.uniform(-0.2f, 0.2f));
      glm::vec3 d(0.0f);
      o[axis] = 4e6f;
      d[axis] = -1.0f;
      rays.push_back({o, 0.0f, d, kInf});
    }
  }
  check_builds(mesh, rays, ref::trace_brute(mesh, rays), "deep chain", true, true, options);
}

// The kernel itself with a stack too small for the tree: it must flag the overflow in the
// status word (which trace() turns into an Error) instead of writing past its stack.
TEST(Trace, StackOverflowIsFlagged) {
  // Chain elements of two triangles each: every level along the x chain has two internal
  // children, and a ray going +x enters the rest of the chain first and pushes the pair.
  const Mesh mesh = deep_chain(16, 2);
  BuildOptions options = test::binary();  // the binary stack kernel (trace/stack.cl)
  options.morton_bits = MortonBits::Bits63;
  options.max_leaf_size = 1;
  Context& context = test::test_context();
  const Bvh bvh = build(context, mesh, options);
  ASSERT_GT(bvh.stats().depth, 8u);
  // Through every x-chain box, missing every triangle: nothing shortens the search.
  std::vector<Ray> rays(64, Ray{{-1e6f, 0.45f, 0.45f}, 0.0f, {1.0f, 0.0f, 0.0f}, kInf});
  auto& ctx = context.impl();
  const detail::BvhImpl& b = bvh.impl();
  for (const char* defines : {"-DSTACK_SIZE=4", "-DSTACK_SIZE=4 -DCLBVH_STACK_WIDE=1"}) {
    for (const char* name : {"traverse_stack_closest", "traverse_stack_any"}) {
      cl::Kernel& kernel = ctx.kernel("trace/stack.cl", name, defines);
      detail::Buffer ray_buffer, out, status;
      ctx.upload(ray_buffer, std::span<const Ray>(rays), "rays");
      ctx.ensure(out, rays.size() * sizeof(Hit), "hits");
      const cl_uint zero = 0;
      ctx.ensure(status, sizeof zero, "status");
      ctx.write(status, &zero, sizeof zero, "status");
      const detail::TraceLaunch launch{static_cast<cl_uint>(rays.size()), b.info.root,
                                       b.info.root_count};
      detail::ContextImpl::set_args(kernel, launch, ray_buffer, b.binary()->nodes, b.tris, b.order,
                                    out, status);
      ctx.launch(kernel, rays.size(), 64);
      cl_uint flags = 0;
      ctx.read(status, &flags, sizeof flags, "status");
      EXPECT_EQ(flags, CLBVH_STATUS_STACK_OVERFLOW) << name << " " << defines;
    }
  }
  // The library sizes the stack from the depth, so the same rays trace normally.
  const std::vector<Hit> hits = trace(context, bvh, rays);
  const std::vector<Hit> expected = ref::trace_brute(mesh, rays);
  expect_hits(hits, expected, rays, mesh, "deep chain, library stack");
}

TEST(Trace, StackSizeFollowsDepth) {
  EXPECT_EQ(detail::stack_size_for_depth(0), 64u);
  EXPECT_EQ(detail::stack_size_for_depth(63), 64u);
  EXPECT_EQ(detail::stack_size_for_depth(64), 64u);
  EXPECT_EQ(detail::stack_size_for_depth(65), 96u);
  EXPECT_EQ(detail::stack_size_for_depth(96), 96u);
  EXPECT_EQ(detail::stack_size_for_depth(97), 128u);
  // The 4-wide visit holds at most 3 ceil(depth / 2) entries.
  EXPECT_EQ(detail::stack_size_wide(0), 64u);
  EXPECT_EQ(detail::stack_size_wide(42), 64u);  // 63
  EXPECT_EQ(detail::stack_size_wide(43), 96u);  // 66
  EXPECT_EQ(detail::stack_size_wide(63), 96u);
  EXPECT_EQ(detail::stack_size_wide(64), 96u);
  EXPECT_EQ(detail::stack_size_wide(65), 128u);  // 99
}

// Auto is the default and takes Stack with the cpu kernel shape, whose default visit there is
// the 4-wide one; the gpu shape takes Stackless and the binary visit.
TEST(Trace, AutoTraversalTakesStackOnCpus) {
  Context& ctx = test::test_context();
  EXPECT_EQ(TraceOptions{}.traversal, Traversal::Auto);
  const bool cpu = ctx.kernel_shape() == KernelShape::Cpu;
  EXPECT_EQ(detail::resolve_traversal(ctx.impl(), Traversal::Auto),
            cpu ? Traversal::Stack : Traversal::Stackless);
  EXPECT_EQ(detail::resolve_traversal(ctx.impl(), Traversal::Stackless), Traversal::Stackless);
  EXPECT_EQ(detail::stack_width(ctx.impl(), TraceOptions{}, "test"), cpu ? 4u : 2u);
}

// Packets::Auto takes packets for rays that are coherent in the order given (camera rays in
// row order, short rays from their hits) and not for the same rays in random order, nor where
// the packet kernel does not apply; On and Off force it.
TEST(Trace, PacketsFollowTheRaysCoherence) {
  Context& ctx = test::test_context();
  if (ctx.kernel_shape() != KernelShape::Cpu) GTEST_SKIP() << "packets are the cpu shape's";
  const Mesh mesh = scenes::icosphere(3);
  const Bvh bvh = build(ctx, mesh);
  std::vector<Ray> camera;
  add_camera_rays(camera, {0.3f, 0.5f, 3.0f}, {0, 0, 0}, 128, 96, 0.8f);
  const double diagonal = 2.0 * std::sqrt(3.0);
  EXPECT_TRUE(detail::coherent_rays(camera, diagonal));
  const TraceOptions automatic;
  EXPECT_TRUE(detail::use_packets(ctx.impl(), bvh.impl(), camera, automatic));

  // Short rays from the hits of finer camera rays, in the same order: origins near one another.
  std::vector<Ray> fine;
  add_camera_rays(fine, {0.3f, 0.5f, 3.0f}, {0, 0, 0}, 512, 384, 0.8f);
  const std::vector<Hit> hits = trace(ctx, bvh, fine);
  std::vector<Ray> spawned;
  detail::Pcg32 rng(7);
  for (std::size_t i = 0; i < fine.size(); ++i) {
    if (hits[i].prim == kMiss) continue;
    const glm::vec3 p = fine[i].origin + hits[i].t * fine[i].dir;
    const glm::vec3 d(rng.next_float() - 0.5f, rng.next_float() - 0.5f, rng.next_float() - 0.5f);
    spawned.push_back(Ray{p, 1e-4f, d, 0.3f});
  }
  EXPECT_TRUE(detail::coherent_rays(spawned, diagonal));

  std::vector<Ray> shuffled = camera;
  std::shuffle(shuffled.begin(), shuffled.end(), std::mt19937(3));
  EXPECT_FALSE(detail::coherent_rays(shuffled, diagonal));
  EXPECT_FALSE(detail::use_packets(ctx.impl(), bvh.impl(), shuffled, automatic));
  // Packets of fewer than two valid rays are not counted: incoherent rays among many that
  // miss by definition (the secondary rays of camera rays that missed) stay incoherent.
  std::vector<Ray> sparse;
  for (std::size_t i = 0; i < shuffled.size(); ++i) {
    sparse.push_back(i % 16 < 2 ? shuffled[i] : Ray{{0, 0, 0}, 1.0f, {1, 0, 0}, 0.0f});
  }
  EXPECT_FALSE(detail::coherent_rays(sparse, diagonal));
  // The sample does not keep to one image column: 256 rows of 256 rays whose first 16 miss by
  // definition (an even stride of 32 packets would see only those).
  std::vector<Ray> rows;
  for (std::size_t i = 0; i < 256 * 256; ++i) {
    rows.push_back(i % 256 < 16 ? Ray{{0, 0, 0}, 1.0f, {1, 0, 0}, 0.0f}
                                : shuffled[i % shuffled.size()]);
  }
  EXPECT_FALSE(detail::coherent_rays(rows, diagonal));
  // Rays that hit nothing by definition (NaN origins) say nothing against packets.
  EXPECT_TRUE(
      detail::coherent_rays(std::vector<Ray>(40, Ray{{kNaN, 0, 0}, 0, {1, 0, 0}, kInf}), diagonal));

  TraceOptions on, off;
  on.packets = Packets::On;
  off.packets = Packets::Off;
  EXPECT_TRUE(detail::use_packets(ctx.impl(), bvh.impl(), shuffled, on));
  EXPECT_FALSE(detail::use_packets(ctx.impl(), bvh.impl(), camera, off));
  std::vector<TraversalCounters> counters;
  TraceOptions counted = on;
  counted.counters = &counters;
  EXPECT_FALSE(detail::use_packets(ctx.impl(), bvh.impl(), camera, counted))
      << "the statistics variant traces one ray per work-item";
  BuildOptions implicit;
  implicit.builder = Builder::Implicit;
  const Bvh implicit_bvh = build(ctx, mesh, implicit);
  EXPECT_FALSE(detail::use_packets(ctx.impl(), implicit_bvh.impl(), camera, on));

  // Every tail of a packet: the same hits as one ray per work-item, on both queries.
  for (const std::size_t count : {1u, 2u, 7u, 8u, 9u, 15u, 17u}) {
    const std::span<const Ray> part(shuffled.data(), count);
    std::vector<Hit> want = trace(ctx, bvh, part, off);
    std::vector<Hit> got = trace(ctx, bvh, part, on);
    for (std::size_t i = 0; i < count; ++i) {
      EXPECT_TRUE(test::same_hit(got[i], want[i])) << count << " rays, ray " << i;
    }
    EXPECT_EQ(occluded(ctx, bvh, part, on), occluded(ctx, bvh, part, off)) << count << " rays";
  }
}

// The binary visit (stack_width 2), the 4-wide one and the stackless kernel give the same
// hits bit for bit on every ray of the four scenes, at both leaf sizes; the binary visit also
// agrees with the oracle (the 4-wide one is checked against it by the tests above).
TEST(Trace, VisitWidthsAnswerTheSame) {
  Context& ctx = test::test_context();
  for (const char* name : {"icosphere", "random_soup", "closed_room", "dense_object_in_room"}) {
    const Case& c = scene_case(name);
    for (const unsigned leaf : {1u, 4u}) {
      BuildOptions build_options;
      build_options.max_leaf_size = leaf;
      const Bvh bvh = build(ctx, c.mesh, build_options);
      const std::string what = std::string(name) + " (max_leaf_size " + std::to_string(leaf) + ")";
      TraceOptions wide, binary, packets, stackless;
      wide.traversal = binary.traversal = packets.traversal = Traversal::Stack;
      wide.stack_width = 4;
      binary.stack_width = 2;
      wide.packets = binary.packets = Packets::Off;
      packets.packets = Packets::On;
      stackless.traversal = Traversal::Stackless;
      const std::vector<Hit> w = trace(ctx, bvh, c.rays, wide);
      const std::vector<Hit> b = trace(ctx, bvh, c.rays, binary);
      const std::vector<Hit> p = trace(ctx, bvh, c.rays, packets);
      const std::vector<Hit> k = trace(ctx, bvh, c.rays, stackless);
      std::size_t differ = 0;
      for (std::size_t i = 0; i < w.size(); ++i) {
        differ += !same_hit(w[i], b[i]) || !same_hit(w[i], p[i]) || !same_hit(w[i], k[i]);
      }
      EXPECT_EQ(differ, 0u) << what << ": the visits disagree";
      expect_hits(b, c.expected, c.rays, c.mesh, what + ", binary visit");
      expect_hits(p, c.expected, c.rays, c.mesh, what + ", packets");
      const std::vector<std::uint8_t> wo = occluded(ctx, bvh, c.rays, wide);
      EXPECT_EQ(wo, occluded(ctx, bvh, c.rays, binary)) << what;
      EXPECT_EQ(wo, occluded(ctx, bvh, c.rays, packets)) << what << ", packets";
      EXPECT_EQ(wo, occluded(ctx, bvh, c.rays, stackless)) << what;
    }
  }
}

TEST(Trace, StackWidthOtherThan024IsAnError) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, scenes::icosphere(1));
  const std::vector<Ray> rays = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}};
  for (const unsigned width : {1u, 3u, 8u}) {
    TraceOptions options;
    options.stack_width = width;
    try {
      trace(ctx, bvh, rays, options);
      ADD_FAILURE() << "stack_width " << width << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("stack_width"), std::string::npos) << e.what();
    }
    EXPECT_THROW(occluded(ctx, bvh, rays, options), Error);
  }
}

// --- Statistics variant, options, errors ---------------------------------------------------

// The statistics build answers exactly as the default build and counts something for every hit.
TEST(Trace, StatisticsVariantCountsAndAgrees) {
  const Case& c = scene_case("closed_room");
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, c.mesh);
  const std::vector<Hit> plain = trace(ctx, bvh, c.rays);
  std::vector<TraversalCounters> counters;
  TraceOptions options;
  options.counters = &counters;
  const std::vector<Hit> hits = trace(ctx, bvh, c.rays, options);
  ASSERT_EQ(hits.size(), plain.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < hits.size(); ++i) differ += !same_hit(hits[i], plain[i]);
  EXPECT_EQ(differ, 0u) << "the statistics variant answers differently";
  ASSERT_EQ(counters.size(), c.rays.size());
  std::size_t visits = 0;
  for (std::size_t i = 0; i < hits.size(); ++i) {
    visits += counters[i].node_visits;
    if (hits[i].prim != kMiss) {
      ASSERT_GT(counters[i].node_visits, 0u) << i;
      ASSERT_GT(counters[i].triangle_tests, 0u) << i;
    }
    ASSERT_LE(counters[i].node_visits, bvh.stats().nodes) << i;
  }
  EXPECT_GT(visits, c.rays.size());

  std::vector<TraversalCounters> any_counters;
  options.counters = &any_counters;
  EXPECT_EQ(occluded(ctx, bvh, c.rays, options), occluded(ctx, bvh, c.rays));
  ASSERT_EQ(any_counters.size(), c.rays.size());
  std::size_t any_tests = 0, closest_tests = 0;
  for (std::size_t i = 0; i < hits.size(); ++i) {
    any_tests += any_counters[i].triangle_tests;
    closest_tests += counters[i].triangle_tests;
  }
  EXPECT_LT(any_tests, closest_tests) << "any-hit stops early, so it tests fewer triangles";
}

// The kernels have no barriers, but a local size of 1 and an odd global remainder are cheap to
// cover (the global size is rounded up and work-items past the ray count must do nothing).
TEST(Trace, LocalSizesAgree) {
  const Case& c = scene_case("random_soup");
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, c.mesh);
  const std::span<const Ray> rays = std::span<const Ray>(c.rays).first(c.rays.size() - 7);
  const std::vector<Hit> expected(c.expected.begin(), c.expected.begin() + rays.size());
  for (const std::size_t local : {1u, 16u, 128u}) {
    TraceOptions options;
    options.local_size = local;
    const std::string label = "local size " + std::to_string(local);
    expect_hits(trace(ctx, bvh, rays, options), expected, rays, c.mesh, label);
    expect_occluded(occluded(ctx, bvh, rays, options), expected, rays, c.mesh, label);
  }
}

TEST(Trace, StacklessAnswersTheSameAsStack) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, scenes::icosphere(1));
  TraceOptions stackless, stack;
  stackless.traversal = Traversal::Stackless;
  stack.traversal = Traversal::Stack;
  const std::vector<Ray> rays = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}, {{0, 3, 0}, 0, {0, 1, 0}, kInf}};
  const auto a = trace(ctx, bvh, rays, stackless), b = trace(ctx, bvh, rays, stack);
  for (std::size_t i = 0; i < rays.size(); ++i) EXPECT_TRUE(same_hit(a[i], b[i])) << i;
  EXPECT_EQ(occluded(ctx, bvh, rays, stackless), occluded(ctx, bvh, rays, stack));
}

TEST(Trace, ForeignBvhIsRejected) {
  Context& ctx = test::test_context();
  const Bvh unbuilt;  // belongs to no context
  const std::vector<Ray> rays = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}};
  EXPECT_THROW(trace(ctx, unbuilt, rays), Error);
  EXPECT_THROW(occluded(ctx, unbuilt, rays), Error);
}

TEST(Trace, OversizedLocalSizeIsAnError) {
  Context& ctx = test::test_context();
  const Bvh bvh = build(ctx, scenes::icosphere(1));
  TraceOptions options;
  options.local_size = std::size_t{1} << 30;
  const std::vector<Ray> rays = {{{0, 0, 3}, 0, {0, 0, -1}, kInf}};
  EXPECT_THROW(trace(ctx, bvh, rays, options), Error);
}

}  // namespace
}  // namespace clbvh
