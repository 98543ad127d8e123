// The cases of the stability suite (issue 8): scenes and rays where a builder or a traversal is
// pushed to its breaking point, and the run of one builder x traversal against the brute-force
// oracle. Shared by tests/stability_test.cpp (which asserts) and `clbvh bench --stability`
// (which prints the table of benchmarks/README.md); header-only, so the tool needs none of the
// test sources.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <glm/common.hpp>
#include <glm/geometric.hpp>
#include <glm/vec3.hpp>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "lib/oracle.hpp"
#include "lib/trace.hpp"
#include "tests/support/rays.hpp"

namespace clbvh::test {

struct BuilderChoice {
  const char* name;
  Builder builder;
  bool quantize = false;  // Implicit: BuildOptions::implicit.quantize
  unsigned width = 2;     // BuildOptions::width (0: Auto)
  /// `options` with this builder.
  void apply(BuildOptions& options) const {
    options.builder = builder;
    options.implicit.quantize = quantize;
    options.width = width;
  }
  /// A wide tree: every traversal runs the one wide kernel.
  bool wide() const { return width == 4 || width == 8; }
};

/// The builders every stability case runs: the binary trees, two wide ones, and the defaults
/// (Auto builder and width).
inline constexpr BuilderChoice kStabilityBuilders[] = {
    {"apetrei", Builder::Apetrei},
    {"hlbvh", Builder::Hlbvh},
    {"implicit", Builder::Implicit},
    {"implicit_q", Builder::Implicit, true},
    {"apetrei_w8", Builder::Apetrei, false, 8},
    {"hlbvh_w4", Builder::Hlbvh, false, 4},
    {"auto", Builder::Auto, false, 0},
};

struct TraversalChoice {
  const char* name;
  Traversal traversal;
  unsigned stack_width = 0;  // TraceOptions::stack_width (0: the device's, 4-wide on CPUs)
  Packets packets = Packets::Off;
  void apply(TraceOptions& t) const {
    t.traversal = traversal;
    t.stack_width = stack_width;
    t.packets = packets;
  }
};

inline constexpr TraversalChoice kStabilityTraversals[] = {
    {"stack", Traversal::Stack},
    {"stack2", Traversal::Stack, 2},
    {"packets", Traversal::Stack, 0, Packets::On},
    {"stackless", Traversal::Stackless},
};

/// Whether builder x traversal runs a kernel of its own: on an explicitly wide tree "stack2"
/// and "stackless" run the kernel of "stack" (trace/wide.cl), so only "stack" and "packets"
/// (trace/wide_packet.cl) run there.
inline bool distinct_run(const BuilderChoice& b, const TraversalChoice& t) {
  if (!b.wide()) return true;
  return t.traversal == Traversal::Stack && t.stack_width == 0;
}

// --- Scenes ----------------------------------------------------------------------------------

inline void append(Mesh& to, const Mesh& from) {
  const auto base = static_cast<std::uint32_t>(to.vertices.size());
  to.vertices.insert(to.vertices.end(), from.vertices.begin(), from.vertices.end());
  for (const glm::uvec3& t : from.triangles) to.triangles.push_back(t + glm::uvec3(base));
}

inline Mesh transformed(Mesh mesh, float scale, glm::vec3 offset) {
  for (glm::vec3& v : mesh.vertices) v = v * scale + offset;
  return mesh;
}

/// n triangles of sizes 1 .. n, each rotated about the y axis by its own angle, whose centroids
/// are all exactly the origin: every Morton code is 0.
inline Mesh all_centroids_equal(std::size_t n) {
  Mesh mesh;
  for (std::size_t i = 0; i < n; ++i) {
    const float s = 1.0f + static_cast<float>(i);
    const float a = 0.7f * static_cast<float>(i);
    const float c = s * std::cos(a), z = s * std::sin(a);
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{-c, -s, -z}, {c, -s, z}, {0.0f, 2.0f * s, 0.0f}});
    mesh.triangles.emplace_back(base, base + 1, base + 2);
  }
  return mesh;
}

/// `copies` identical triangles (one Morton code, one box) among `others` random ones.
inline Mesh coincident_triangles(std::size_t copies, std::size_t others) {
  Mesh mesh = scenes::random_soup(others, 77, 0.2f);
  const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
  mesh.vertices.insert(mesh.vertices.end(),
                       {{0.3f, 0.3f, 0.5f}, {0.7f, 0.35f, 0.5f}, {0.4f, 0.8f, 0.5f}});
  for (std::size_t i = 0; i < copies; ++i) mesh.triangles.emplace_back(base, base + 1, base + 2);
  return mesh;
}

/// Random triangles in the plane z = 0: the scene box has zero extent on z.
inline Mesh flat_scene(std::size_t n) {
  Mesh mesh = scenes::random_soup(n, 78, 0.2f);
  for (glm::vec3& v : mesh.vertices) v.z = 0.0f;
  return mesh;
}

/// A geometric series of positions along each axis: `copies` coincident triangles at 2^-i for
/// i = 0 .. 20 on x, then y, then z, and `group` at the corner 0. Under 63-bit codes each 2^-i
/// separates at its own code bit, so the tree is a chain of about 3 x 21 levels over a
/// balanced tree of the group: deeper than 63 levels for a large group. Each triangle lies in
/// the half y + z <= 0 of its box (relative to its centroid), so many rays cross boxes and
/// miss their triangles.
inline Mesh geometric_series(std::uint32_t group, int copies) {
  Mesh mesh;
  const float s = 0x1p-24f;
  auto add = [&](glm::vec3 c) {
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.push_back(c + glm::vec3(-s, -s, 0.0f));
    mesh.vertices.push_back(c + glm::vec3(s, -s, s));
    mesh.vertices.push_back(c + glm::vec3(0.0f, s, -s));
    mesh.triangles.emplace_back(base, base + 1, base + 2);
  };
  for (std::uint32_t i = 0; i < group; ++i) add(glm::vec3(0.0f));
  for (int axis = 0; axis < 3; ++axis) {
    for (int i = 0; i <= 20; ++i) {
      glm::vec3 c(0.0f);
      c[axis] = std::ldexp(1.0f, -i);
      for (int k = 0; k < copies; ++k) add(c);
    }
  }
  add(glm::vec3(1.0f));
  return mesh;
}

/// Rays for a deep tree: aimed at triangles, random, and along each axis through the chain
/// (origins within 1e-7 of the axis, so they pass the boxes of every chain element).
inline std::vector<Ray> deep_rays(const Mesh& mesh, std::uint32_t seed, int aimed = 6000,
                                  int random = 2000, int per_axis = 700) {
  RayMaker rm(seed);
  const Aabb box = bounds_of(mesh);
  const glm::vec3 pad = (box.upper - box.lower) * 0.25f;
  std::vector<Ray> rays;
  for (int i = 0; i < aimed; ++i) {
    const glm::vec3 origin = rm.in_box(box.lower - pad, box.upper + pad);
    const std::size_t t = rm.index(mesh.triangles.size());
    rays.push_back({origin, 0.0f, rm.on_triangle(mesh, t) - origin, i % 2 == 0 ? kInf : 1.0f});
  }
  for (int i = 0; i < random; ++i) {
    rays.push_back({rm.in_box(box.lower - pad, box.upper + pad), 0.0f, rm.direction(), kInf});
  }
  for (int axis = 0; axis < 3; ++axis) {
    for (int i = 0; i < per_axis; ++i) {
      glm::vec3 o(rm.uniform(-1e-7f, 1e-7f), rm.uniform(-1e-7f, 1e-7f), rm.uniform(-1e-7f, 1e-7f));
      glm::vec3 d(0.0f);
      o[axis] = 2.0f;
      d[axis] = -1.0f;
      rays.push_back({o, 0.0f, d, kInf});
    }
  }
  return rays;
}

/// A triangle whose three indices are equal, a triangle with two equal vertices, three distinct
/// collinear vertices, and a triangle of three copies of one point, each `copies` times,
/// scattered among the 320 triangles of an icosphere of radius 0.5 at (0.5, 0.5, 0.5).
/// Returns the indices of the degenerate triangles in `degenerate`.
inline Mesh degenerate_mix(std::size_t copies, std::vector<std::uint32_t>* degenerate) {
  Mesh mesh = scenes::icosphere(2, glm::vec3(0.5f), 0.5f);
  RayMaker rm(79);
  for (std::size_t i = 0; i < copies; ++i) {
    const glm::vec3 p = rm.in_box(glm::vec3(-0.2f), glm::vec3(1.2f));
    const glm::vec3 q = p + 0.3f * rm.direction();
    const auto b = static_cast<std::uint32_t>(mesh.vertices.size());
    const float f = rm.uniform(0.1f, 0.9f);
    mesh.vertices.insert(mesh.vertices.end(), {p, q, p + f * (q - p), p + 2.0f * (q - p)});
    const std::uint32_t first = static_cast<std::uint32_t>(mesh.triangles.size());
    mesh.triangles.emplace_back(b, b, b);          // all three indices equal
    mesh.triangles.emplace_back(b, b + 1, b + 1);  // two equal vertices: zero area
    mesh.triangles.emplace_back(b, b + 2, b + 1);  // collinear, p between
    mesh.triangles.emplace_back(b, b + 1, b + 3);  // collinear, q between
    mesh.vertices.insert(mesh.vertices.end(), {q, q, q});
    mesh.triangles.emplace_back(b + 4, b + 5, b + 6);  // three copies of one point
    if (degenerate != nullptr) {
      for (std::uint32_t k = 0; k < 5; ++k) degenerate->push_back(first + k);
    }
  }
  return mesh;
}

// --- Rays --------------------------------------------------------------------------------------

/// The usual mix: a 48 x 32 camera from `eye` towards the box centre, random rays, rays aimed
/// at triangles, axis-parallel rays with +-0 components and rays along edges (about
/// 1536 + 5 * `count` rays).
inline std::vector<Ray> mixed_rays(const Mesh& mesh, glm::vec3 eye, std::uint32_t seed,
                                   std::size_t count) {
  RayMaker rm(seed);
  const Aabb box = bounds_of(mesh);
  std::vector<Ray> rays;
  add_camera_rays(rays, eye, 0.5f * (box.lower + box.upper), 48, 32, 0.8f);
  add_random_rays(rays, rm, box, count);
  add_aimed_rays(rays, rm, mesh, box, 2 * count);
  add_axis_rays(rays, rm, box, count);
  add_edge_rays(rays, rm, mesh, count / 9);
  return rays;
}

/// From each point inside a closed mesh, a ray aimed exactly at every vertex and every edge
/// midpoint: watertightness as Woop, Benthin & Wald 2013 define it ("Watertight Ray/Triangle
/// Intersection", JCGT 2(1)): no ray through an edge or a vertex slips between the triangles.
inline std::vector<Ray> rays_to_vertices_and_edges(const Mesh& mesh,
                                                   const std::vector<glm::vec3>& inside) {
  std::vector<glm::vec3> targets = mesh.vertices;
  for (const glm::uvec3& t : mesh.triangles) {
    const glm::vec3 v[3] = {mesh.vertices[t.x], mesh.vertices[t.y], mesh.vertices[t.z]};
    for (int e = 0; e < 3; ++e) targets.push_back((v[e] + v[(e + 1) % 3]) * 0.5f);
  }
  std::vector<Ray> rays;
  for (const glm::vec3& o : inside) {
    for (const glm::vec3& p : targets) rays.push_back({o, 0.0f, p - o, kInf});
  }
  return rays;
}

/// Rays starting on surfaces: from random points of random triangles (a quarter from vertices)
/// in random directions, with tmin cycling through 0, 1e-7, 1e-4 of the scene size.
inline std::vector<Ray> rays_from_surfaces(const Mesh& mesh, std::uint32_t seed,
                                           std::size_t count) {
  RayMaker rm(seed);
  const Aabb box = bounds_of(mesh);
  const float size = glm::length(box.upper - box.lower);
  const float tmins[3] = {0.0f, 1e-7f * size, 1e-4f * size};
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < count; ++i) {
    const glm::vec3 o = i % 4 == 0 ? mesh.vertices[rm.index(mesh.vertices.size())]
                                   : rm.on_triangle(mesh, rm.index(mesh.triangles.size()));
    const glm::vec3 d = glm::normalize(rm.direction());
    rays.push_back({o, tmins[i % 3], d, kInf});
  }
  return rays;
}

/// Rays at an icosphere from outside whose directions have huge (1e30, 1e38), tiny (1e-30) and
/// denormal (1e-40, 1e-45) components: scaled unit directions, and unit directions with the
/// minor components replaced by denormals of either sign.
inline std::vector<Ray> extreme_direction_rays(const Mesh& mesh, std::uint32_t seed,
                                               std::size_t count) {
  RayMaker rm(seed);
  const float scales[] = {1e30f, 1e38f, 1e-30f, 0x1p-126f, 1e-40f};
  const float denormals[] = {1e-40f, -1e-40f, 1e-45f, -1e-45f, 0.0f, -0.0f};
  std::vector<Ray> rays;
  for (std::size_t i = 0; i < count; ++i) {
    const glm::vec3 target = rm.on_triangle(mesh, rm.index(mesh.triangles.size()));
    const glm::vec3 origin = target - 3.0f * glm::normalize(rm.direction());
    glm::vec3 d = glm::normalize(target - origin);
    switch (i % 3) {
      case 0:
        d *= scales[rm.index(5)];
        break;
      case 1: {
        // Keep the largest component, make the others denormal: a near axis-parallel ray.
        int major = 0;
        for (int k = 1; k < 3; ++k) major = std::fabs(d[k]) > std::fabs(d[major]) ? k : major;
        for (int k = 0; k < 3; ++k) {
          if (k != major) d[k] = denormals[rm.index(6)];
        }
        if (rm.coin()) d *= 1e30f;
        break;
      }
      default:
        // Every component denormal or huge.
        for (int k = 0; k < 3; ++k) d[k] = (d[k] < 0 ? -1.0f : 1.0f) * scales[rm.index(5)];
        break;
    }
    // Every fourth ray reaches back to t = -inf (the far planes behind the origin).
    rays.push_back({origin, i % 4 == 3 ? -kInf : 0.0f, d, kInf});
  }
  return rays;
}

// --- Cases -------------------------------------------------------------------------------------

struct StabilityCase {
  std::string name;
  Mesh mesh;
  std::vector<Ray> rays;
  BuildOptions options;  // the builder is set per run
  bool closed = false;   // every ray starts inside a closed mesh: a miss is a leak
};

/// The names of every case, in table order.
inline const std::vector<std::string>& stability_case_names() {
  static const std::vector<std::string> names = {
      "morton: all centroids equal",
      "morton: 3000 coincident triangles",
      "morton: flat scene (z extent 0)",
      "morton: teapot in a stadium",
      "deep: geometric series, 1024 at the corner",
      "deep: geometric series, 16 at the corner",
      "precision: 1e5 from the origin, details of 1",
      "precision: scene of size 1e-6",
      "precision: extents of 1e30",
      "precision: mixed scales 1e-3 .. 1e4",
      "precision: rays from surfaces (tmin 0, small)",
      "precision: grazing edges",
      "precision: axis-parallel, +-0 components",
      "precision: huge and denormal directions",
      "watertight: icosphere",
      "watertight: box of subdivided quads",
      "degenerate: zero-area and collinear mixed in",
      "degenerate: single triangle",
      "degenerate: empty mesh",
  };
  return names;
}

/// The case `name` (one of stability_case_names()).
inline StabilityCase stability_case(const std::string& name) {
  StabilityCase c;
  c.name = name;
  if (name == "morton: all centroids equal") {
    c.mesh = all_centroids_equal(1000);
    c.rays = mixed_rays(c.mesh, {300.0f, 900.0f, 2500.0f}, 201, 1500);
  } else if (name == "morton: 3000 coincident triangles") {
    c.mesh = coincident_triangles(3000, 200);
    c.rays = mixed_rays(c.mesh, {0.5f, 0.6f, 2.0f}, 202, 1000);
  } else if (name == "morton: flat scene (z extent 0)") {
    c.mesh = flat_scene(3000);  // edges up to 0.2: about a third of the plane covered
    c.rays = mixed_rays(c.mesh, {0.5f, -0.5f, 1.0f}, 203, 1500);
    // Rays in the plane itself, along and across it.
    RayMaker rm(213);
    for (int i = 0; i < 1500; ++i) {
      const glm::vec3 o(rm.uniform(-0.2f, 1.2f), rm.uniform(-0.2f, 1.2f), 0.0f);
      glm::vec3 d = rm.direction();
      d.z = i % 2 == 0 ? 0.0f : -0.0f;
      c.rays.push_back({o, 0.0f, d, kInf});
    }
  } else if (name == "morton: teapot in a stadium") {
    c.mesh = scenes::dense_object_in_room(4, 1000.0f);  // 5120 + 12 triangles
    c.rays = mixed_rays(c.mesh, {0.0f, 0.005f, 0.05f}, 204, 1000);
    RayMaker rm(214);
    Mesh object = c.mesh;
    object.triangles.resize(5120);
    add_aimed_rays(c.rays, rm, object, bounds_of(object), 3000);
    add_camera_rays(c.rays, {0.02f, 0.01f, 0.03f}, {0, 0, 0}, 48, 32, 0.5f);
  } else if (name == "deep: geometric series, 1024 at the corner") {
    c.mesh = geometric_series(1024, 2);
    c.options.morton_bits = MortonBits::Bits63;
    c.options.max_leaf_size = 1;
    c.rays = deep_rays(c.mesh, 205);
  } else if (name == "deep: geometric series, 16 at the corner") {
    c.mesh = geometric_series(16, 1);
    c.options.morton_bits = MortonBits::Auto;
    c.rays = deep_rays(c.mesh, 206);
  } else if (name == "precision: 1e5 from the origin, details of 1") {
    const glm::vec3 at(1e5f, -1e5f, 1e5f);
    c.mesh = scenes::icosphere(3, at, 1.0f);
    append(c.mesh, transformed(scenes::random_soup(2000, 80, 0.02f), 50.0f, at - glm::vec3(25.0f)));
    c.rays = mixed_rays(c.mesh, at + glm::vec3(3.0f, 2.0f, 4.0f), 207, 1500);
  } else if (name == "precision: scene of size 1e-6") {
    c.mesh = scenes::icosphere(3, glm::vec3(0.0f), 1e-6f);
    append(c.mesh, transformed(scenes::random_soup(1000, 81, 0.1f), 2e-6f, glm::vec3(-1e-6f)));
    c.rays = mixed_rays(c.mesh, {1e-6f, 2e-6f, 3e-6f}, 208, 1500);
  } else if (name == "precision: extents of 1e30") {
    c.mesh = transformed(scenes::closed_room(4), 1e30f, glm::vec3(0.0f));
    append(c.mesh, scenes::icosphere(2, glm::vec3(0.0f), 1e29f));
    append(c.mesh, transformed(scenes::random_soup(500, 82, 0.1f), 1e30f, glm::vec3(-5e29f)));
    c.rays = mixed_rays(c.mesh, {2e29f, 3e29f, 8e29f}, 209, 1000);
  } else if (name == "precision: mixed scales 1e-3 .. 1e4") {
    c.mesh = transformed(scenes::closed_room(4), 1e4f, glm::vec3(0.0f));
    append(c.mesh, scenes::icosphere(3, glm::vec3(0.0f), 1e-3f));
    append(c.mesh, transformed(scenes::random_soup(1000, 83, 0.1f), 2.0f, glm::vec3(-1.0f)));
    append(c.mesh, scenes::icosphere(2, glm::vec3(3000.0f, 0.0f, 0.0f), 500.0f));
    c.rays = mixed_rays(c.mesh, {0.01f, 0.004f, 0.02f}, 210, 1000);
    RayMaker rm(220);
    add_camera_rays(c.rays, {5.0f, 3.0f, 8.0f}, {0, 0, 0}, 48, 32, 0.8f);
    Mesh tiny;
    append(tiny, scenes::icosphere(3, glm::vec3(0.0f), 1e-3f));
    add_aimed_rays(c.rays, rm, tiny, bounds_of(tiny), 2000);
  } else if (name == "precision: rays from surfaces (tmin 0, small)") {
    c.mesh = scenes::closed_room(6);
    append(c.mesh, scenes::icosphere(3, glm::vec3(0.2f, -0.3f, 0.1f), 0.5f));
    append(c.mesh, transformed(scenes::random_soup(400, 84, 0.2f), 1.0f, glm::vec3(-0.5f)));
    c.rays = rays_from_surfaces(c.mesh, 211, 12000);
  } else if (name == "precision: grazing edges") {
    c.mesh = scenes::closed_room(6);
    append(c.mesh, scenes::icosphere(2, glm::vec3(0.1f), 0.6f));
    RayMaker rm(212);
    add_edge_rays(c.rays, rm, c.mesh, 1400);
  } else if (name == "precision: axis-parallel, +-0 components") {
    c.mesh = scenes::closed_room(8);
    append(c.mesh, scenes::icosphere(2, glm::vec3(0.0f), 0.5f));
    RayMaker rm(215);
    add_axis_rays(c.rays, rm, bounds_of(c.mesh), 6000, 0.0f);
    // From the walls' own lattice (edges and vertices exactly on the ray lines).
    for (int i = 0; i < 6000; ++i) {
      glm::vec3 o(static_cast<float>(static_cast<int>(rm.index(17)) - 8) / 8.0f,
                  static_cast<float>(static_cast<int>(rm.index(17)) - 8) / 8.0f,
                  static_cast<float>(static_cast<int>(rm.index(17)) - 8) / 8.0f);
      glm::vec3 d(rm.coin() ? 0.0f : -0.0f, rm.coin() ? 0.0f : -0.0f, rm.coin() ? 0.0f : -0.0f);
      d[i % 3] = rm.coin() ? 1.0f : -1.0f;
      c.rays.push_back({o, 0.0f, d, kInf});
    }
  } else if (name == "precision: huge and denormal directions") {
    c.mesh = scenes::icosphere(3);
    append(c.mesh, scenes::closed_room(4));
    Mesh sphere = scenes::icosphere(3);
    c.rays = extreme_direction_rays(sphere, 216, 9000);
  } else if (name == "watertight: icosphere") {
    c.mesh = scenes::icosphere(3);
    c.rays = rays_to_vertices_and_edges(
        c.mesh, {{0, 0, 0}, {0.3f, -0.2f, 0.1f}, {-0.55f, 0.4f, 0.25f}, {0.0f, 0.0f, 0.9f}});
    c.closed = true;
  } else if (name == "watertight: box of subdivided quads") {
    c.mesh = scenes::closed_room(8);
    c.rays = rays_to_vertices_and_edges(
        c.mesh, {{0, 0, 0}, {0.25f, 0.5f, -0.75f}, {0.1f, -0.33f, 0.7f}, {-0.999f, 0.5f, 0.5f}});
    c.closed = true;
  } else if (name == "degenerate: zero-area and collinear mixed in") {
    c.mesh = degenerate_mix(300, nullptr);
    c.rays = mixed_rays(c.mesh, {0.5f, 0.6f, 3.0f}, 217, 1500);
    // Rays through the degenerate triangles' points and along their lines.
    RayMaker rm(218);
    for (std::size_t i = 320; i < c.mesh.triangles.size(); ++i) {
      const glm::uvec3 t = c.mesh.triangles[i];
      const glm::vec3 a = c.mesh.vertices[t.x], b = c.mesh.vertices[t.y];
      const glm::vec3 o = rm.in_box(glm::vec3(-1.0f), glm::vec3(2.0f));
      c.rays.push_back({o, 0.0f, a - o, kInf});
      c.rays.push_back({o, 0.0f, 0.5f * (a + b) - o, kInf});
      if (a != b) c.rays.push_back({a - (b - a), 0.0f, b - a, kInf});
    }
  } else if (name == "degenerate: single triangle") {
    c.mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    c.mesh.triangles = {{0, 1, 2}};
    c.rays = mixed_rays(c.mesh, {0.3f, 0.2f, 2.0f}, 219, 1000);
  } else if (name == "degenerate: empty mesh") {
    RayMaker rm(221);
    Aabb box;
    box.lower = glm::vec3(-1.0f);
    box.upper = glm::vec3(1.0f);
    add_random_rays(c.rays, rm, box, 1000);
  }
  return c;
}

// --- Refit ------------------------------------------------------------------------------------

/// A mesh and the same triangles with moved vertices.
struct Deformation {
  std::string name;
  Mesh original;
  Mesh moved;
};

/// The deformations of the refit stress case: an icosphere(4) stretched 3x and twisted, and a
/// soup of 4000 small triangles exploded (each triangle moved rigidly by up to `a` times the
/// scene size per axis, a = 0.1, 0.3, 1): the refitted tree keeps the old neighbourhoods.
inline std::vector<Deformation> refit_deformations() {
  std::vector<Deformation> out;
  const Mesh sphere = scenes::icosphere(4);
  Deformation stretch{"sphere stretched 3x", sphere, sphere};
  Deformation twist{"sphere twisted", sphere, sphere};
  for (std::size_t i = 0; i < sphere.vertices.size(); ++i) {
    const glm::vec3 v = sphere.vertices[i];
    stretch.moved.vertices[i] = v * glm::vec3(3.0f, 1.0f, 0.5f);
    const float a = 2.0f * v.y;
    twist.moved.vertices[i] = {v.x * std::cos(a) - v.z * std::sin(a), 2.0f * v.y,
                               v.x * std::sin(a) + v.z * std::cos(a)};
  }
  out.push_back(std::move(stretch));
  out.push_back(std::move(twist));
  const Mesh soup = scenes::random_soup(4000, 90, 0.05f);
  for (const float a : {0.1f, 0.3f, 1.0f}) {
    RayMaker rm(91);
    char name[32];
    std::snprintf(name, sizeof name, "soup exploded %g", static_cast<double>(a));
    Deformation d{name, soup, soup};
    for (const glm::uvec3& t : soup.triangles) {
      const glm::vec3 offset = a * rm.in_box(glm::vec3(-1.0f), glm::vec3(1.0f));
      for (int k = 0; k < 3; ++k) d.moved.vertices[t[k]] = soup.vertices[t[k]] + offset;
    }
    out.push_back(std::move(d));
  }
  return out;
}

// --- One builder x traversal against the oracle ----------------------------------------------

/// The figures of one build and one traversal over a case's rays.
struct StabilityRun {
  Bvh::Stats stats;
  std::vector<Hit> hits;               // trace()
  std::vector<std::uint8_t> occluded;  // occluded()
  std::size_t closest_mismatches = 0;  // hits that differ from the oracle in any bit
  std::size_t any_mismatches = 0;      // occluded() != (oracle hit)
  std::size_t leaks = 0;               // closed cases: rays that missed (closest or any)
  std::string first_mismatch;          // the first difference, for messages ("" when none)
  double trace_ms = 0.0;               // wall time of the trace() call (median of `repeats`)
  std::string did;                     // what the library did, in words
};

/// What the library did for this build and traversal, in words: the code width Auto chose,
/// the builder Auto chose, the stack kernel run for Stackless, a stack grown past 64 entries.
inline std::string library_actions(const Bvh::Stats& s, const BuildOptions& options, Builder asked,
                                   Traversal traversal) {
  std::vector<std::string> parts;
  if (s.triangles == 0) parts.emplace_back("empty BVH, no launch");
  if (options.morton_bits == MortonBits::Auto && s.morton_bits == 63) {
    parts.push_back("63-bit codes (" +
                    std::to_string(s.triangles == 0 ? 0 : 100 * s.duplicate_codes / s.triangles) +
                    "% dup. 30-bit)");
  }
  if (asked == Builder::Auto) {
    parts.emplace_back(s.builder == Builder::Hlbvh ? "auto: hlbvh" : "auto: apetrei");
  }
  if (s.builder == Builder::Hlbvh && s.hlbvh.cluster_count <= 1 && s.triangles > 0) {
    parts.emplace_back("1 cluster");
  }
  if (traversal == Traversal::Stackless && s.stackless.fallback) {
    parts.push_back("stack kernel (depth " + std::to_string(s.depth) + " > 63)");
  }
  const unsigned stack = detail::stack_size_for_depth(static_cast<std::uint32_t>(s.depth));
  if ((traversal == Traversal::Stack || s.stackless.fallback) && stack > 64) {
    parts.push_back("stack " + std::to_string(stack) + " entries");
  }
  std::string out;
  for (const std::string& p : parts) out += (out.empty() ? "" : "; ") + p;
  return out.empty() ? "-" : out;
}

/// Builds `c.mesh` with `builder`, traces and tests occlusion of every ray with `traversal`,
/// and compares with `expected` (ref::trace_brute of the rays) bit for bit.
inline StabilityRun run_against_oracle(Context& ctx, const StabilityCase& c,
                                       const std::vector<Hit>& expected,
                                       const BuilderChoice& builder,
                                       const TraversalChoice& traversal, int repeats = 1) {
  BuildOptions options = c.options;
  builder.apply(options);
  const Bvh bvh = build(ctx, c.mesh, options);
  StabilityRun run;
  run.stats = bvh.stats();
  TraceOptions t;
  traversal.apply(t);
  std::vector<double> times;
  if (repeats > 1) run.hits = trace(ctx, bvh, c.rays, t);  // warm-up: kernel build, buffers
  for (int r = 0; r < std::max(1, repeats); ++r) {
    const auto start = std::chrono::steady_clock::now();
    run.hits = trace(ctx, bvh, c.rays, t);
    times.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
            .count());
  }
  std::sort(times.begin(), times.end());
  run.trace_ms = times[times.size() / 2];
  run.occluded = occluded(ctx, bvh, c.rays, t);
  for (std::size_t i = 0; i < c.rays.size(); ++i) {
    const bool closest_ok = same_hit(run.hits[i], expected[i]);
    const bool any_ok = run.occluded[i] == (expected[i].prim != kMiss ? 1 : 0);
    run.closest_mismatches += !closest_ok;
    run.any_mismatches += !any_ok;
    if (c.closed) run.leaks += run.hits[i].prim == kMiss || run.occluded[i] == 0;
    if ((!closest_ok || !any_ok) && run.first_mismatch.empty()) {
      run.first_mismatch = "ray " + std::to_string(i) + " " + describe(c.rays[i]) +
                           "\n  got      " + describe(run.hits[i]) + " occluded " +
                           std::to_string(run.occluded[i]) + "\n  expected " +
                           describe(expected[i]);
    }
  }
  run.did = library_actions(run.stats, options, builder.builder, traversal.traversal);
  return run;
}

}  // namespace clbvh::test
