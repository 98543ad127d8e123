// The CPU ground truth: known hits, ray edge cases, and watertightness on closed meshes.
#include "lib/oracle.hpp"

#include <gtest/gtest.h>

#include <bit>
#include <clbvh/clbvh.hpp>
#include <cmath>
#include <cstdint>
#include <glm/vec2.hpp>
#include <limits>
#include <set>
#include <utility>
#include <vector>

#include "lib/random.hpp"

namespace {

using clbvh::Hit;
using clbvh::kMiss;
using clbvh::Mesh;
using clbvh::Ray;
namespace ref = clbvh::ref;
namespace scenes = clbvh::scenes;

constexpr float kInf = std::numeric_limits<float>::infinity();
constexpr float kNan = std::numeric_limits<float>::quiet_NaN();

Ray make_ray(glm::vec3 origin, glm::vec3 dir, float tmin = 0.0f, float tmax = kInf) {
  return Ray{origin, tmin, dir, tmax};
}

/// The triangle (0,0,0), (1,0,0), (0,1,0) in the z = 0 plane.
Mesh unit_triangle() {
  Mesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  mesh.triangles = {{0, 1, 2}};
  return mesh;
}

/// intersect_triangle on a single triangle; prim 0 on a hit.
Hit intersect(const Ray& ray, glm::vec3 a, glm::vec3 b, glm::vec3 c) {
  Hit hit = ref::kNoHit;
  if (ref::intersect_triangle(ref::WatertightRay(ray), ray, a, b, c, hit.t, hit.u, hit.v)) {
    hit.prim = 0;
  }
  return hit;
}

glm::vec3 random_point(clbvh::detail::Pcg32& rng, float lo, float hi) {
  glm::vec3 p;
  for (int k = 0; k < 3; ++k) p[k] = lo + (hi - lo) * rng.next_float();
  return p;
}

/// Every vertex and every edge midpoint of the mesh.
std::vector<glm::vec3> vertices_and_edge_midpoints(const Mesh& mesh) {
  std::vector<glm::vec3> targets = mesh.vertices;
  std::set<std::pair<std::uint32_t, std::uint32_t>> edges;
  for (const glm::uvec3& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = t[k];
      const std::uint32_t b = t[(k + 1) % 3];
      if (edges.insert({std::min(a, b), std::max(a, b)}).second) {
        targets.push_back((mesh.vertices[a] + mesh.vertices[b]) * 0.5f);
      }
    }
  }
  return targets;
}

/// Rays from `origin` to each target, once with +0 and once with -0 for zero components.
std::vector<Ray> rays_at(glm::vec3 origin, const std::vector<glm::vec3>& targets) {
  std::vector<Ray> rays;
  for (const glm::vec3& target : targets) {
    glm::vec3 dir = target - origin;
    rays.push_back(make_ray(origin, dir));
    for (int k = 0; k < 3; ++k) {
      if (dir[k] == 0.0f) dir[k] = -0.0f;
    }
    rays.push_back(make_ray(origin, dir));
  }
  return rays;
}

/// Rays of `rays` that hit nothing in the mesh.
std::size_t misses(const Mesh& mesh, const std::vector<Ray>& rays) {
  std::size_t count = 0;
  for (const Hit& hit : ref::trace_brute(mesh, rays)) count += hit.prim == kMiss ? 1 : 0;
  return count;
}

TEST(Oracle, KnownHit) {
  const Mesh mesh = unit_triangle();
  const Hit hit = ref::trace_brute(mesh, make_ray({0.25f, 0.5f, -1.0f}, {0, 0, 1}));
  EXPECT_EQ(hit.prim, 0u);
  EXPECT_EQ(hit.t, 1.0f);
  EXPECT_EQ(hit.u, 0.25f);  // weight of the second vertex (1,0,0)
  EXPECT_EQ(hit.v, 0.5f);   // weight of the third vertex (0,1,0)
  // t is in units of |dir|.
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.5f, -1.0f}, {0, 0, 4})).t, 0.25f);
  // From the other side, at a slant.
  const Hit slanted = ref::trace_brute(mesh, make_ray({0.0f, 0.0f, 2.0f}, {0.125f, 0.25f, -1.0f}));
  EXPECT_EQ(slanted.prim, 0u);
  EXPECT_FLOAT_EQ(slanted.t, 2.0f);
  EXPECT_FLOAT_EQ(slanted.u, 0.25f);
  EXPECT_FLOAT_EQ(slanted.v, 0.5f);
}

TEST(Oracle, BothWindingsHit) {
  const Ray ray = make_ray({0.2f, 0.2f, 1.0f}, {0, 0, -1});
  const Hit front = intersect(ray, {0, 0, 0}, {1, 0, 0}, {0, 1, 0});
  const Hit back = intersect(ray, {0, 0, 0}, {0, 1, 0}, {1, 0, 0});
  ASSERT_EQ(front.prim, 0u);
  ASSERT_EQ(back.prim, 0u);
  EXPECT_EQ(front.t, back.t);
  EXPECT_EQ(front.u, back.v);
  EXPECT_EQ(front.v, back.u);
}

TEST(Oracle, RandomTrianglesBarycentrics) {
  clbvh::detail::Pcg32 rng(1);
  for (int i = 0; i < 20000; ++i) {
    const glm::vec3 a = random_point(rng, -1, 1);
    const glm::vec3 b = random_point(rng, -1, 1);
    const glm::vec3 c = random_point(rng, -1, 1);
    // An interior point, away from the edges.
    const float u = 0.05f + 0.4f * rng.next_float();
    const float v = 0.05f + 0.4f * rng.next_float();
    const glm::vec3 p = a + u * (b - a) + v * (c - a);
    const glm::vec3 dir = random_point(rng, -1, 1);
    const float t = 0.5f + rng.next_float();
    const Ray ray = make_ray(p - t * dir, dir);
    const glm::vec3 n = glm::vec3((b - a).y * (c - a).z - (b - a).z * (c - a).y,
                                  (b - a).z * (c - a).x - (b - a).x * (c - a).z,
                                  (b - a).x * (c - a).y - (b - a).y * (c - a).x);
    const float cosine = std::fabs(n.x * dir.x + n.y * dir.y + n.z * dir.z) /
                         (std::sqrt(n.x * n.x + n.y * n.y + n.z * n.z) *
                          std::sqrt(dir.x * dir.x + dir.y * dir.y + dir.z * dir.z));
    if (cosine < 0.05f) continue;  // grazing: loose barycentrics are expected
    const Hit hit = intersect(ray, a, b, c);
    ASSERT_EQ(hit.prim, 0u) << i;
    EXPECT_NEAR(hit.t, t, 2e-4f * t) << i;
    EXPECT_NEAR(hit.u, u, 2e-3f) << i;
    EXPECT_NEAR(hit.v, v, 2e-3f) << i;
  }
}

TEST(Oracle, TminAndTmaxAreInclusive) {
  const glm::vec3 a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  const glm::vec3 origin(0.25f, 0.25f, -1.0f), dir(0, 0, 1);  // hit at exactly t = 1
  EXPECT_EQ(intersect(make_ray(origin, dir, 1.0f, 1.0f), a, b, c).prim, 0u);
  EXPECT_EQ(intersect(make_ray(origin, dir, 0.0f, 1.0f), a, b, c).prim, 0u);
  EXPECT_EQ(intersect(make_ray(origin, dir, 1.0f, kInf), a, b, c).prim, 0u);
  EXPECT_EQ(intersect(make_ray(origin, dir, std::nextafter(1.0f, 2.0f), kInf), a, b, c).prim,
            kMiss);
  EXPECT_EQ(intersect(make_ray(origin, dir, 0.0f, std::nextafter(1.0f, 0.0f)), a, b, c).prim,
            kMiss);
  // Behind the origin only with a negative tmin.
  EXPECT_EQ(intersect(make_ray(origin, -dir), a, b, c).prim, kMiss);
  EXPECT_EQ(intersect(make_ray(origin, -dir, -kInf, kInf), a, b, c).t, -1.0f);
}

TEST(Oracle, NanRayMisses) {
  const Mesh mesh = unit_triangle();
  const Ray good = make_ray({0.25f, 0.25f, -1.0f}, {0, 0, 1});
  ASSERT_EQ(ref::trace_brute(mesh, good).prim, 0u);
  for (int field = 0; field < 8; ++field) {
    Ray ray = good;
    if (field < 3) ray.origin[field] = kNan;
    if (field >= 3 && field < 6) ray.dir[field - 3] = kNan;
    if (field == 6) ray.tmin = kNan;
    if (field == 7) ray.tmax = kNan;
    EXPECT_TRUE(ref::is_degenerate(ray)) << field;
    EXPECT_EQ(ref::trace_brute(mesh, ray).prim, kMiss) << field;
    EXPECT_FALSE(ref::occluded_brute(mesh, ray)) << field;
  }
}

TEST(Oracle, InfiniteOriginOrDirectionMisses) {
  const Mesh mesh = unit_triangle();
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, -kInf}, {0, 0, 1})).prim, kMiss);
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, -1}, {0, 0, kInf})).prim, kMiss);
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, -1}, {-kInf, 0, 1})).prim, kMiss);
}

TEST(Oracle, ZeroDirectionMisses) {
  const Mesh mesh = unit_triangle();
  for (int signs = 0; signs < 8; ++signs) {
    const glm::vec3 dir((signs & 1) ? -0.0f : 0.0f, (signs & 2) ? -0.0f : 0.0f,
                        (signs & 4) ? -0.0f : 0.0f);
    const Ray ray = make_ray({0.25f, 0.25f, 0.0f}, dir, -kInf, kInf);  // origin on the triangle
    EXPECT_TRUE(ref::is_degenerate(ray));
    EXPECT_EQ(ref::trace_brute(mesh, ray).prim, kMiss) << signs;
  }
}

TEST(Oracle, TminAboveTmaxMisses) {
  const Mesh mesh = unit_triangle();
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, -1}, {0, 0, 1}, 2.0f, 0.5f)).prim,
            kMiss);
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, -1}, {0, 0, 1}, kInf, -kInf)).prim,
            kMiss);
  EXPECT_FALSE(ref::is_degenerate(make_ray({0, 0, 0}, {1, 0, 0}, 1.0f, 1.0f)));
  EXPECT_FALSE(ref::is_degenerate(make_ray({0, 0, 0}, {1, 0, 0}, -kInf, kInf)));
}

TEST(Oracle, WatertightRayAxes) {
  const ref::WatertightRay z(make_ray({0, 0, 0}, {0.5f, -0.25f, 2.0f}));
  EXPECT_EQ(z.kz, 2);
  EXPECT_EQ(z.kx, 0);
  EXPECT_EQ(z.ky, 1);
  EXPECT_EQ(z.sx, 0.25f);
  EXPECT_EQ(z.sy, -0.125f);
  EXPECT_EQ(z.sz, 0.5f);
  // dir[kz] < 0 swaps kx and ky.
  const ref::WatertightRay y(make_ray({0, 0, 0}, {0.5f, -4.0f, 1.0f}));
  EXPECT_EQ(y.kz, 1);
  EXPECT_EQ(y.kx, 0);
  EXPECT_EQ(y.ky, 2);
  EXPECT_EQ(y.sz, -0.25f);
  // Ties go to the lowest axis.
  EXPECT_EQ(ref::WatertightRay(make_ray({0, 0, 0}, {1, -1, 1})).kz, 0);
  EXPECT_EQ(ref::WatertightRay(make_ray({0, 0, 0}, {0, -1, 1})).kz, 1);
  EXPECT_TRUE(ref::WatertightRay(make_ray({0, 0, 0}, {0, 0, 0})).degenerate);
}

TEST(Oracle, AxisParallelRaysWithSignedZeros) {
  for (int axis = 0; axis < 3; ++axis) {
    const int u = (axis + 1) % 3;
    const int v = (axis + 2) % 3;
    // A triangle in the plane x[axis] = 2 with legs along u and v.
    glm::vec3 a(0.0f), b(0.0f), c(0.0f);
    a[axis] = b[axis] = c[axis] = 2.0f;
    b[u] = 1.0f;
    c[v] = 1.0f;
    for (const float sign : {1.0f, -1.0f}) {
      for (int zeros = 0; zeros < 4; ++zeros) {
        glm::vec3 origin(0.0f);
        origin[u] = 0.25f;
        origin[v] = 0.5f;
        origin[axis] = sign > 0 ? 0.0f : 4.0f;
        glm::vec3 dir(0.0f);
        dir[u] = (zeros & 1) ? -0.0f : 0.0f;
        dir[v] = (zeros & 2) ? -0.0f : 0.0f;
        dir[axis] = sign;
        const Hit hit = intersect(make_ray(origin, dir), a, b, c);
        ASSERT_EQ(hit.prim, 0u) << axis << " " << sign << " " << zeros;
        EXPECT_EQ(hit.t, 2.0f);
        EXPECT_EQ(hit.u, 0.25f);
        EXPECT_EQ(hit.v, 0.5f);
        // On the triangle's edges and corners too (edge functions exactly 0).
        for (const glm::vec2 at :
             {glm::vec2(0, 0), glm::vec2(1, 0), glm::vec2(0.5f, 0.5f), glm::vec2(0, 0.75f)}) {
          origin[u] = at.x;
          origin[v] = at.y;
          EXPECT_EQ(intersect(make_ray(origin, dir), a, b, c).prim, 0u)
              << axis << " " << sign << " " << zeros << " at " << at.x << "," << at.y;
        }
      }
    }
  }
}

TEST(Oracle, RayInTrianglePlaneMisses) {
  // Seen edge-on, det == 0.
  EXPECT_EQ(intersect(make_ray({-1, 0.25f, 0}, {1, 0, 0}), {0, 0, 0}, {1, 0, 0}, {0, 1, 0}).prim,
            kMiss);
  EXPECT_EQ(intersect(make_ray({-1, -1, 0}, {1, 1, 0}), {0, 0, 0}, {1, 0, 0}, {0, 1, 0}).prim,
            kMiss);
}

TEST(Oracle, RaysAtEveryVertexAndEdgeOfIcosphere) {
  const Mesh mesh = scenes::icosphere(3);
  const std::vector<glm::vec3> targets = vertices_and_edge_midpoints(mesh);
  ASSERT_EQ(targets.size(), 642u + 1920u);
  for (const glm::vec3 origin : {glm::vec3(0.0f), glm::vec3(0.1f, -0.2f, 0.3f),
                                 glm::vec3(-0.5f, 0.5f, 0.0f), glm::vec3(0.0f, 0.0f, 0.9f)}) {
    EXPECT_EQ(misses(mesh, rays_at(origin, targets)), 0u)
        << origin.x << " " << origin.y << " " << origin.z;
  }
}

TEST(Oracle, RaysAtEveryVertexAndEdgeOfClosedRoom) {
  const Mesh mesh = scenes::closed_room(4);
  const std::vector<glm::vec3> targets = vertices_and_edge_midpoints(mesh);
  // Lattice origins make axis-parallel and diagonal rays through grid edges and corners.
  for (const glm::vec3 origin :
       {glm::vec3(0.0f), glm::vec3(0.5f, -0.5f, 0.0f), glm::vec3(0.5f, 0.5f, 0.5f),
        glm::vec3(-0.75f, 0.25f, 0.5f), glm::vec3(0.123f, -0.456f, 0.789f)}) {
    EXPECT_EQ(misses(mesh, rays_at(origin, targets)), 0u)
        << origin.x << " " << origin.y << " " << origin.z;
  }
}

TEST(Oracle, RandomRaysFromInsideClosedMeshes) {
  clbvh::detail::Pcg32 rng(11);
  std::vector<Ray> rays;
  for (int i = 0; i < 20000; ++i) {
    rays.push_back(make_ray(random_point(rng, -0.5f, 0.5f), random_point(rng, -1.0f, 1.0f)));
  }
  EXPECT_EQ(misses(scenes::icosphere(2), rays), 0u);
  EXPECT_EQ(misses(scenes::closed_room(3), rays), 0u);
}

TEST(Oracle, RayThroughSharedEdge) {
  // Two triangles sharing edge (a, b), in opposite directions; a ray aimed at a point of the
  // edge hits at least one of them, whatever the rounding.
  clbvh::detail::Pcg32 rng(5);
  int double_hits = 0;
  for (int i = 0; i < 20000; ++i) {
    const glm::vec3 a = random_point(rng, -1, 1);
    const glm::vec3 b = random_point(rng, -1, 1);
    const glm::vec3 c = random_point(rng, -1, 1);
    const glm::vec3 d = random_point(rng, -1, 1);
    const float s = 0.01f + 0.98f * rng.next_float();  // not right at a or b
    const glm::vec3 target = a + s * (b - a);
    const glm::vec3 origin = random_point(rng, -3, 3);
    const Ray ray = make_ray(origin, target - origin);
    const bool first = intersect(ray, a, b, c).prim == 0;
    const bool second = intersect(ray, b, a, d).prim == 0;
    // Only if c and d lie on different sides of the plane through the ray and the edge does the
    // ray need to hit: otherwise it passes along the outside of a fold.
    const glm::vec3 e = b - a;
    const glm::vec3 w = ray.dir;
    const glm::vec3 n(e.y * w.z - e.z * w.y, e.z * w.x - e.x * w.z, e.x * w.y - e.y * w.x);
    const float side_c = n.x * (c - a).x + n.y * (c - a).y + n.z * (c - a).z;
    const float side_d = n.x * (d - a).x + n.y * (d - a).y + n.z * (d - a).z;
    const float margin = 1e-3f * std::sqrt(n.x * n.x + n.y * n.y + n.z * n.z);
    if (side_c * side_d >= 0.0f || std::fabs(side_c) < margin || std::fabs(side_d) < margin) {
      continue;
    }
    EXPECT_TRUE(first || second) << i;
    double_hits += first && second ? 1 : 0;
  }
  RecordProperty("double_hits", double_hits);
}

TEST(Oracle, TieGoesToSmallerIndex) {
  // The same triangle three times, and a neighbour sharing the hit edge.
  Mesh mesh;
  mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
  mesh.triangles = {{1, 3, 2}, {0, 1, 2}, {0, 1, 2}, {2, 1, 0}};
  // Inside triangles 1..3 only: prim 1.
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, 1}, {0, 0, -1})).prim, 1u);
  // On the shared edge x + y = 1: all four at t = 1, prim 0.
  const Hit edge = ref::trace_brute(mesh, make_ray({0.5f, 0.5f, 1}, {0, 0, -1}));
  EXPECT_EQ(edge.prim, 0u);
  EXPECT_EQ(edge.t, 1.0f);
  // A strictly closer triangle later in the list wins.
  mesh.vertices.insert(mesh.vertices.end(), {{0, 0, 0.5f}, {1, 0, 0.5f}, {0, 1, 0.5f}});
  mesh.triangles.push_back({4, 5, 6});
  EXPECT_EQ(ref::trace_brute(mesh, make_ray({0.25f, 0.25f, 1}, {0, 0, -1})).prim, 4u);
}

TEST(Oracle, DegenerateTriangleNeverHit) {
  // Collinear triangles at general rays can be hit (see intersect_triangle); these cannot.
  clbvh::detail::Pcg32 rng(9);
  for (int i = 0; i < 20000; ++i) {
    const glm::vec3 a = random_point(rng, -1, 1);
    const glm::vec3 b = random_point(rng, -1, 1);
    const glm::vec3 origin = random_point(rng, -3, 3);
    const glm::vec3 target = a + rng.next_float() * (b - a);
    const Ray ray = make_ray(origin, target - origin, -kInf, kInf);
    // Two equal vertices, in every position, and all three equal.
    EXPECT_EQ(intersect(ray, a, a, b).prim, kMiss) << i;
    EXPECT_EQ(intersect(ray, a, b, a).prim, kMiss) << i;
    EXPECT_EQ(intersect(ray, b, a, a).prim, kMiss) << i;
    EXPECT_EQ(intersect(make_ray(origin, a - origin, -kInf, kInf), a, a, a).prim, kMiss) << i;
  }
  // Collinear distinct vertices on a grid, axis-parallel rays: the projection stays exact.
  for (int axis = 0; axis < 3; ++axis) {
    glm::vec3 dir(0.0f);
    dir[axis] = 1.0f;
    for (const float x : {0.0f, 0.5f, 1.0f, 2.0f}) {
      const glm::vec3 origin(x, x, x);
      EXPECT_EQ(
          intersect(make_ray(origin - dir, dir, -kInf, kInf), {0, 0, 0}, {1, 1, 1}, {2, 2, 2}).prim,
          kMiss);
    }
  }
}

TEST(Oracle, OccludedAgreesWithTrace) {
  const Mesh mesh = scenes::random_soup(300, 3, 0.2f);
  clbvh::detail::Pcg32 rng(4);
  std::vector<Ray> rays;
  for (int i = 0; i < 20000; ++i) {
    const float tmax = rng.next_float() < 0.5f ? kInf : 2.0f * rng.next_float();
    rays.push_back(make_ray(random_point(rng, -0.2f, 1.2f), random_point(rng, -1, 1), 0.0f, tmax));
  }
  rays.push_back(make_ray({0, 0, 0}, {0, 0, 0}));  // degenerate
  const std::vector<Hit> hits = ref::trace_brute(mesh, rays);
  const std::vector<std::uint8_t> occluded = ref::occluded_brute(mesh, rays);
  ASSERT_EQ(hits.size(), rays.size());
  ASSERT_EQ(occluded.size(), rays.size());
  std::size_t hit_count = 0;
  for (std::size_t i = 0; i < rays.size(); i += 1) {
    EXPECT_EQ(occluded[i] != 0, hits[i].prim != kMiss) << i;
    hit_count += hits[i].prim != kMiss ? 1 : 0;
    if (i % 97 == 0) {  // the span versions match the single-ray ones
      const Hit single = ref::trace_brute(mesh, rays[i]);
      EXPECT_EQ(single.prim, hits[i].prim);
      EXPECT_EQ(single.t, hits[i].t);
      EXPECT_EQ(single.u, hits[i].u);
      EXPECT_EQ(single.v, hits[i].v);
      EXPECT_EQ(ref::occluded_brute(mesh, rays[i]), occluded[i] != 0);
    }
    if (hits[i].prim != kMiss) {
      EXPECT_GE(hits[i].t, rays[i].tmin);
      EXPECT_LE(hits[i].t, rays[i].tmax);
    }
  }
  EXPECT_GT(hit_count, rays.size() / 20);  // the test sees both outcomes
  EXPECT_LT(hit_count, rays.size());
}

TEST(Oracle, SameBitsOnEveryPlatform) {
  // A golden hash of 20000 closest hits. The rays are built with exact operations only, so
  // the value pins intersect_triangle's formula: it was equal with GCC 12 at -O0 and at -O3
  // -march=native -ffp-contract=fast and with Clang 14 at -O2 -march=native. If it changes,
  // the formula order changed, and the kernels must change with it.
  const Mesh mesh = scenes::random_soup(500, 21, 0.3f);
  clbvh::detail::Pcg32 rng(22);
  std::vector<Ray> rays;
  for (int i = 0; i < 20000; ++i) {
    glm::vec3 origin;
    glm::vec3 dir;
    for (int k = 0; k < 3; ++k) {
      origin[k] = rng.next_float() * 2.0f - 0.5f;  // exact
      dir[k] = rng.next_float() * 2.0f - 1.0f;     // exact
    }
    rays.push_back(make_ray(origin, dir));
  }
  std::uint64_t hash = 0xcbf29ce484222325ull;
  std::size_t hit_count = 0;
  for (const Hit& hit : ref::trace_brute(mesh, rays)) {
    for (const std::uint32_t word :
         {std::bit_cast<std::uint32_t>(hit.t), std::bit_cast<std::uint32_t>(hit.u),
          std::bit_cast<std::uint32_t>(hit.v), hit.prim}) {
      for (int byte = 0; byte < 4; ++byte) {
        hash ^= (word >> (8 * byte)) & 0xffu;
        hash *= 0x100000001b3ull;
      }
    }
    hit_count += hit.prim != kMiss ? 1 : 0;
  }
  EXPECT_EQ(hit_count, 2061u);
  EXPECT_EQ(hash, 0xbd3120a0de3f16cfull);
}

TEST(Oracle, MissIsNoHit) {
  const Hit hit = ref::trace_brute(unit_triangle(), make_ray({5, 5, 5}, {0, 0, 1}));
  EXPECT_EQ(hit.prim, kMiss);
  EXPECT_EQ(hit.t, kInf);
  EXPECT_EQ(hit.u, 0.0f);
  EXPECT_EQ(hit.v, 0.0f);
  EXPECT_EQ(ref::trace_brute(Mesh{}, make_ray({0, 0, 0}, {0, 0, 1})).prim, kMiss);
}

TEST(Oracle, InvalidMeshThrows) {
  Mesh mesh = unit_triangle();
  mesh.triangles.push_back({0, 1, 3});
  const Ray ray = make_ray({0.25f, 0.25f, -1}, {0, 0, 1});
  EXPECT_THROW(ref::trace_brute(mesh, ray), clbvh::Error);
  EXPECT_THROW(ref::occluded_brute(mesh, ray), clbvh::Error);
  EXPECT_THROW(ref::trace_brute(mesh, std::vector<Ray>{ray}), clbvh::Error);
  mesh = unit_triangle();
  mesh.vertices[0].x = kNan;
  EXPECT_THROW(ref::occluded_brute(mesh, std::vector<Ray>{ray}), clbvh::Error);
}

}  // namespace
