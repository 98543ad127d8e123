#include "lib/verify.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <glm/geometric.hpp>
#include <limits>
#include <numbers>
#include <numeric>
#include <span>
#include <sstream>
#include <utility>

#include "host/context_impl.hpp"
#include "host/radix_sort.hpp"
#include "host/stages.hpp"
#include "lib/oracle.hpp"
#include "lib/random.hpp"
#include "lib/reference.hpp"

namespace clbvh::detail {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

struct Scene {
  std::string name;
  Mesh mesh;
  std::vector<Ray> rays;
  std::vector<Hit> closest;           // the oracle's
  std::vector<std::uint8_t> blocked;  // the oracle's any-hit answers
};

struct Box {
  glm::vec3 lo{kInf};
  glm::vec3 hi{-kInf};
};

Box box_of(const Mesh& mesh) {
  Box b;
  for (const glm::vec3& v : mesh.vertices) {
    b.lo = glm::min(b.lo, v);
    b.hi = glm::max(b.hi, v);
  }
  return b;
}

Mesh transformed(Mesh mesh, float scale, glm::vec3 offset) {
  for (glm::vec3& v : mesh.vertices) v = v * scale + offset;
  return mesh;
}

void append(Mesh& to, const Mesh& from) {
  const auto base = static_cast<std::uint32_t>(to.vertices.size());
  to.vertices.insert(to.vertices.end(), from.vertices.begin(), from.vertices.end());
  for (const glm::uvec3& t : from.triangles) to.triangles.push_back(t + base);
}

// Triangles turned about one point, so every centroid is that point (Morton codes all equal).
Mesh equal_centroids(std::size_t n) {
  Mesh mesh;
  for (std::size_t i = 0; i < n; ++i) {
    const double angle = 2.0 * std::numbers::pi * static_cast<double>(i) / static_cast<double>(n);
    const auto c = static_cast<float>(std::cos(angle));
    const auto s = static_cast<float>(std::sin(angle));
    const auto z = static_cast<float>(0.3 * std::sin(3.0 * angle));
    const auto base = static_cast<std::uint32_t>(mesh.vertices.size());
    mesh.vertices.insert(mesh.vertices.end(), {{c, s, z}, {-s, c, -z}, {s - c, -c - s, 0.0f}});
    mesh.triangles.push_back({base, base + 1, base + 2});
  }
  return mesh;
}

// The rays of one scene: a camera grid towards the box centre from `eye`, random rays, rays
// aimed at random points of triangles, at their vertices and edge midpoints (shared edges and
// grazing), axis-parallel rays with +-0 components, rays leaving surfaces and a few
// degenerate ones (which miss).
std::vector<Ray> rays_for(const Mesh& mesh, glm::vec3 eye, std::uint32_t seed, bool tiny) {
  Pcg32 rng(seed);
  const Box box = box_of(mesh);
  // The box enlarged on every axis by its largest extent (a flat scene's rays do not all start
  // in its plane).
  const glm::vec3 extent = box.hi - box.lo;
  const glm::vec3 size(std::max({extent.x, extent.y, extent.z, 1e-30f}));
  const glm::vec3 centre = 0.5f * (box.lo + box.hi);
  auto in_box = [&](float grow) {
    return box.lo - grow * size +
           (1.0f + 2.0f * grow) * size *
               glm::vec3(rng.next_float(), rng.next_float(), rng.next_float());
  };
  auto direction = [&] {
    glm::vec3 d;
    do {
      d = glm::vec3(rng.next_float(), rng.next_float(), rng.next_float()) * 2.0f - 1.0f;
    } while (glm::dot(d, d) < 1e-4f);
    return d;
  };
  auto point_on = [&](std::size_t t) {
    const glm::uvec3 tri = mesh.triangles[t];
    float u = rng.next_float(), v = rng.next_float();
    if (u + v > 1.0f) u = 1.0f - u, v = 1.0f - v;
    return mesh.vertices[tri.x] + u * (mesh.vertices[tri.y] - mesh.vertices[tri.x]) +
           v * (mesh.vertices[tri.z] - mesh.vertices[tri.x]);
  };
  const std::size_t tris = mesh.triangles.size();
  auto some_triangle = [&] { return static_cast<std::size_t>(rng.next_u32() % tris); };

  std::vector<Ray> rays;
  const int grid = tiny ? 5 : 12;
  const glm::vec3 forward = centre - eye;
  const glm::vec3 right = glm::length(glm::cross(forward, glm::vec3(0, 1, 0))) > 0.0f
                              ? glm::cross(forward, glm::vec3(0, 1, 0))
                              : glm::vec3(1, 0, 0);
  const glm::vec3 up = glm::cross(right, forward);
  for (int y = 0; y < grid; ++y) {
    for (int x = 0; x < grid; ++x) {
      const float sx = (static_cast<float>(x) + 0.5f) / static_cast<float>(grid) * 2.0f - 1.0f;
      const float sy = (static_cast<float>(y) + 0.5f) / static_cast<float>(grid) * 2.0f - 1.0f;
      rays.push_back({eye, 0.0f, forward + sx * right + sy * up, kInf});
    }
  }
  const std::size_t each = tiny ? 12 : 100;
  for (std::size_t i = 0; i < each; ++i) rays.push_back({in_box(0.25f), 0.0f, direction(), kInf});
  for (std::size_t i = 0; tris > 0 && i < each; ++i) {
    const glm::vec3 from = in_box(0.25f);
    const float tmax = i % 3 == 0 ? kInf : (i % 3 == 1 ? 1.0f : 0.5f);
    rays.push_back({from, 0.0f, point_on(some_triangle()) - from, tmax});
  }
  for (std::size_t i = 0; tris > 0 && i < each / 2; ++i) {
    const glm::uvec3 tri = mesh.triangles[some_triangle()];
    const auto corner = static_cast<glm::length_t>(i % 3);
    const glm::vec3 a = mesh.vertices[tri[corner]], b = mesh.vertices[tri[(corner + 1) % 3]];
    const glm::vec3 target = i % 2 == 0 ? a : 0.5f * (a + b);
    const glm::vec3 from = in_box(0.25f);
    rays.push_back({from, 0.0f, target - from, kInf});
    // Along the edge itself: grazing every triangle that shares it.
    rays.push_back({a - (b - a), 0.0f, b - a, kInf});
  }
  for (std::size_t i = 0; i < each / 2; ++i) {
    glm::vec3 d(0.0f);
    const auto axis = static_cast<glm::length_t>(i % 3);
    d[axis] = (i / 3) % 2 == 0 ? 1.0f : -1.0f;
    d[(axis + 1) % 3] = (i / 6) % 2 == 0 ? 0.0f : -0.0f;
    rays.push_back({in_box(0.1f), 0.0f, d, kInf});
  }
  // Secondary rays leave a surface with tmin a little above 0, as renderers give them.
  const float offset = 1e-4f * glm::length(size);
  for (std::size_t i = 0; tris > 0 && i < each / 3; ++i) {
    rays.push_back({point_on(some_triangle()), offset, direction(), kInf});
  }
  const float nan = std::numeric_limits<float>::quiet_NaN();
  rays.push_back({centre, 0.0f, glm::vec3(0.0f), kInf});      // zero direction
  rays.push_back({glm::vec3(nan), 0.0f, direction(), kInf});  // NaN origin
  rays.push_back({eye, 2.0f, forward, 1.0f});                 // tmin > tmax
  rays.push_back({eye, 1.0f, forward, 1.0f});                 // a point interval
  return rays;
}

std::vector<Scene> make_scenes(VerifyScale scale) {
  const bool tiny = scale == VerifyScale::Tiny;
  std::vector<std::pair<std::string, Mesh>> meshes;
  Mesh one;
  one.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  one.triangles = {{0, 1, 2}};
  meshes.emplace_back("one triangle", one);
  Mesh coincident;
  for (int i = 0; i < 6; ++i) append(coincident, one);
  append(coincident, scenes::random_soup(tiny ? 10 : 40, 3));
  meshes.emplace_back("coincident triangles", coincident);
  meshes.emplace_back("all centroids equal", equal_centroids(tiny ? 24 : 96));
  Mesh flat = scenes::random_soup(tiny ? 40 : 300, 4, 0.2f);
  for (glm::vec3& v : flat.vertices) v.z = 0.0f;
  meshes.emplace_back("flat (z extent 0)", flat);
  meshes.emplace_back("icosphere", scenes::icosphere(tiny ? 1 : 2));
  meshes.emplace_back("closed room", scenes::closed_room(tiny ? 2 : 4));
  meshes.emplace_back("random soup", scenes::random_soup(tiny ? 60 : 600, 5));
  meshes.emplace_back("small object in a stadium", scenes::dense_object_in_room(tiny ? 0 : 1));
  meshes.emplace_back("far from the origin", transformed(scenes::random_soup(tiny ? 40 : 200, 6),
                                                         1.0f, {1e5f, -2e5f, 3e5f}));
  meshes.emplace_back("size 1e-6", transformed(scenes::random_soup(tiny ? 40 : 200, 7), 1e-6f,
                                               {1e-6f, 0.0f, -1e-6f}));

  std::vector<Scene> out;
  std::uint32_t seed = 1000;
  for (auto& [name, mesh] : meshes) {
    const Box box = box_of(mesh);
    const glm::vec3 size = box.hi - box.lo;
    // Outside for most; inside the closed room and the stadium.
    const bool inside = name == "closed room" || name == "small object in a stadium";
    const glm::vec3 centre = 0.5f * (box.lo + box.hi);
    const glm::vec3 eye =
        inside ? centre + glm::vec3(0.13f, 0.07f, 0.21f) * size
               : centre + glm::vec3(0.4f, 0.7f, 1.9f) * glm::max(size.x, glm::max(size.y, size.z));
    Scene s{name, std::move(mesh), {}, {}, {}};
    s.rays = rays_for(s.mesh, eye, ++seed, tiny);
    s.closest = ref::trace_brute(s.mesh, s.rays);
    s.blocked = ref::occluded_brute(s.mesh, s.rays);
    out.push_back(std::move(s));
  }
  return out;
}

struct BuildCase {
  std::string name;
  BuildOptions options;
};

// The explicit builders' binary trees (width 2) with leaves of up to 1 and 4, and their wide
// trees: 4-wide with leaves of up to 4, 8-wide with leaves of up to 8 (BuildOptions::width).
// On a device that cuts loops short (Mesa llvmpipe, slow: every wide kernel variant compiles
// and runs there for minutes) the wide trees of Apetrei only.
std::vector<BuildCase> build_cases(bool slow_device, VerifyKernels kernels) {
  std::vector<BuildCase> cases;
  const struct { unsigned width, leaf; } shapes[] = {{2, 1}, {2, 4}, {4, 4}, {8, 8}};
  for (const auto [width, leaf] : shapes) {
    if (kernels == VerifyKernels::Auto && width == 8) continue;
    const std::string shape = (width == 2 ? "" : " " + std::to_string(width) + "-wide") +
                              ", leaves of up to " + std::to_string(leaf);
    BuildOptions o;
    o.width = width;
    o.max_leaf_size = leaf;
    o.builder = Builder::Apetrei;
    cases.push_back({"Apetrei" + shape, o});
    if (slow_device && width > 2) continue;
    o.builder = Builder::Hlbvh;
    cases.push_back({"HLBVH" + shape, o});
    o.hlbvh.cluster_sah = true;
    cases.push_back({"HLBVH cluster_sah" + shape, o});
  }
  BuildOptions implicit;
  implicit.builder = Builder::Implicit;
  cases.push_back({"Implicit", implicit});
  return cases;
}

struct TraceCase {
  std::string name;
  TraceOptions options;
};

// The traversals of a tree: implicit trees have one stack kernel; wide trees one kernel per ray
// and one of packets (TraceOptions::stack_width does not apply), Stackless running the former.
std::vector<TraceCase> trace_cases(bool implicit, bool wide, VerifyKernels kernels) {
  std::vector<TraceCase> cases;
  TraceOptions o;
  if (kernels == VerifyKernels::Auto) {
    o.packets = Packets::Off;  // one kernel pair per tree kind, whatever the rays
    cases.push_back({"auto traversal", o});
    return cases;
  }
  o.traversal = Traversal::Stack;
  o.packets = Packets::Off;
  if (implicit) {
    cases.push_back({"stack", o});
  } else if (wide) {
    cases.push_back({"stack", o});
    o.packets = Packets::On;
    cases.push_back({"stack, packets", o});
  } else {
    o.stack_width = 2;
    cases.push_back({"stack, 2-wide visit", o});
    o.stack_width = 4;
    cases.push_back({"stack, 4-wide visit", o});
    o.stack_width = 0;
    o.packets = Packets::On;
    cases.push_back({"stack, packets", o});
  }
  o = {};
  o.traversal = Traversal::Stackless;
  cases.push_back({"stackless", o});
  return cases;
}

std::string describe_ray(const Ray& r) {
  std::ostringstream out;
  out.precision(9);
  out << "ray (" << r.origin.x << ", " << r.origin.y << ", " << r.origin.z << ") + t (" << r.dir.x
      << ", " << r.dir.y << ", " << r.dir.z << "), t in [" << r.tmin << ", " << r.tmax << "]";
  return out.str();
}

std::string describe_hit(const Hit& h) {
  char text[128];
  std::snprintf(text, sizeof text, "hit %u at t %a (u %a, v %a)", h.prim, h.t, h.u, h.v);
  return text;
}

void check_scene(Context& context, const Bvh& bvh, const Scene& s, const TraceOptions& options,
                 VerifyResult& r) {
  const std::vector<Hit> hits = trace(context, bvh, s.rays, options);
  const std::vector<std::uint8_t> blocked = occluded(context, bvh, s.rays, options);
  r.checked += 2 * s.rays.size();
  for (std::size_t i = 0; i < s.rays.size(); ++i) {
    const bool closest_ok = ref::agrees_with_oracle(s.mesh, s.rays[i], hits[i], s.closest[i]);
    // Any hit: where the oracle's closest hit is one of its float artifacts, either answer.
    const bool any_ok = blocked[i] == s.blocked[i] ||
                        ref::agrees_with_oracle(s.mesh, s.rays[i], ref::kNoHit, s.closest[i]);
    r.wrong += !closest_ok;
    r.wrong += !any_ok;
    if ((!closest_ok || !any_ok) && r.first_wrong.empty()) {
      std::ostringstream out;
      out << s.name << ", ray " << i << ": " << describe_ray(s.rays[i]) << ": "
          << (closest_ok ? "occluded " + std::to_string(blocked[i]) : describe_hit(hits[i]))
          << ", oracle: " << describe_hit(s.closest[i]);
      r.first_wrong = out.str();
    }
  }
}

void verify_traces(Context& context, VerifyScale scale, VerifyKernels kernels,
                   const std::function<void(VerifyResult&&)>& add) {
  const std::vector<Scene> scenes = make_scenes(scale);
  for (const BuildCase& b : build_cases(context.impl().loop_limit() != SIZE_MAX, kernels)) {
    // One build per scene, kept for every traversal.
    std::vector<Bvh> bvhs;
    std::string build_error;
    try {
      for (const Scene& s : scenes) bvhs.push_back(build(context, s.mesh, b.options));
    } catch (const Error& e) {
      build_error = e.what();
    }
    for (const TraceCase& t :
         trace_cases(b.options.builder == Builder::Implicit, b.options.width > 2, kernels)) {
      VerifyResult r;
      r.group = "trace";
      r.name = b.name + " / " + t.name;
      r.error = build_error;
      for (std::size_t i = 0; r.error.empty() && i < scenes.size(); ++i) {
        try {
          check_scene(context, bvhs[i], scenes[i], t.options, r);
        } catch (const Error& e) {
          r.error = scenes[i].name + ": " + e.what();
        }
      }
      add(std::move(r));
    }
  }
}

template <class Key>
std::vector<Key> random_keys(std::size_t n, std::uint64_t seed, unsigned significant_bits) {
  Pcg32 rng(seed);
  std::vector<Key> keys(n);
  for (Key& k : keys) {
    k = rng.next_u32();
    if constexpr (sizeof(Key) == 8) k = (k << 32) | rng.next_u32();
    if (significant_bits < sizeof(Key) * 8) k &= (Key{1} << significant_bits) - 1;
    // Every fourth key shares its top byte with many others (a skewed top digit).
    if (rng.next_u32() % 4 == 0) k &= ~(Key{0xFF} << (significant_bits - 8));
  }
  return keys;
}

template <class Key>
void check_sort(ContextImpl& ctx, RadixSorter& sorter, std::size_t n, unsigned significant_bits,
                const SortConfig& config, VerifyResult& r) {
  const auto keys = random_keys<Key>(n, n * 31 + significant_bits, significant_bits);
  std::vector<std::uint32_t> values(n);
  std::iota(values.begin(), values.end(), 0u);
  Buffer key_buffer, value_buffer;
  ctx.upload(key_buffer, std::span<const Key>(keys), "verify keys");
  ctx.upload(value_buffer, std::span<const std::uint32_t>(values), "verify values");
  sorter.sort(ctx, key_buffer, value_buffer, n, sizeof(Key) * 8, significant_bits, config);
  const auto got_keys = ctx.download<Key>(key_buffer, n, "sorted keys");
  const auto got_values = ctx.download<std::uint32_t>(value_buffer, n, "sorted values");
  std::vector<std::uint32_t> order = values;
  std::stable_sort(order.begin(), order.end(),
                   [&](std::uint32_t a, std::uint32_t b) { return keys[a] < keys[b]; });
  r.checked += n;
  for (std::size_t i = 0; i < n; ++i) {
    if (got_keys[i] == keys[order[i]] && got_values[i] == order[i]) continue;
    ++r.wrong;
    if (r.first_wrong.empty()) {
      r.first_wrong = std::to_string(n) + " keys of " + std::to_string(sizeof(Key) * 8) +
                      " bits (" + std::to_string(significant_bits) +
                      " significant): first difference at " + std::to_string(i);
    }
  }
}

void verify_sorts(Context& context, VerifyScale scale,
                  const std::function<void(VerifyResult&&)>& add) {
  ContextImpl& ctx = context.impl();
  const std::vector<std::size_t> sizes =
      scale == VerifyScale::Tiny ? std::vector<std::size_t>{0, 1, 17, 1000, 2053}
                                 : std::vector<std::size_t>{0, 1, 2, 17, 1000, 5003, 20011};
  struct Variant {
    const char* name;
    SortVariant variant;
    std::size_t split_min_count;
    std::size_t small_below;
  };
  const Variant variants[] = {{"cpu variant, one work-item", SortVariant::Cpu, SIZE_MAX, SIZE_MAX},
                              {"cpu variant, plain passes", SortVariant::Cpu, SIZE_MAX, 1},
                              {"cpu variant, split by the top digit", SortVariant::Cpu, 1, 1},
                              {"gpu variant", SortVariant::Gpu, 0, 0}};
  for (const Variant& v : variants) {
    VerifyResult r;
    r.group = "sort";
    r.name = std::string("radix sort, ") + v.name;
    RadixSorter sorter;
    try {
      for (const std::size_t n : sizes) {
        SortConfig config;
        config.variant = v.variant;
        config.split_min_count = v.split_min_count;
        config.small_below = v.small_below;
        check_sort<std::uint32_t>(ctx, sorter, n, 32, config, r);
        check_sort<std::uint64_t>(ctx, sorter, n, 63, config, r);
        config.bits_per_pass = 4;
        check_sort<std::uint32_t>(ctx, sorter, n, 30, config, r);
      }
    } catch (const Error& e) {
      r.error = e.what();
    }
    add(std::move(r));
  }
}

void verify_morton(Context& context, VerifyScale scale,
                   const std::function<void(VerifyResult&&)>& add) {
  ContextImpl& ctx = context.impl();
  const bool tiny = scale == VerifyScale::Tiny;
  Mesh flat = scenes::random_soup(tiny ? 50 : 500, 8);
  for (glm::vec3& v : flat.vertices) v.y = 0.5f;
  const std::pair<const char*, Mesh> meshes[] = {
      {"random soup", scenes::random_soup(tiny ? 130 : 2000, 9)},
      {"flat", flat},
      {"all centroids equal", equal_centroids(tiny ? 9 : 65)}};
  for (const auto shape : {MortonShape::PerTriangle, MortonShape::Lanes}) {
    VerifyResult r;
    r.group = "morton";
    r.name = std::string("scene bounds and Morton codes, ") +
             (shape == MortonShape::Lanes ? "lanes" : "one triangle per work-item");
    try {
      for (const auto& [name, mesh] : meshes) {
        DeviceMesh dmesh;
        Buffer partials, bounds, keys, values;
        upload_mesh(ctx, mesh.vertices, mesh.triangles, dmesh);
        compute_bounds(ctx, dmesh, partials, bounds);
        SceneBounds got{};
        ctx.read(bounds, &got, sizeof got, "verify bounds");
        const SceneBounds expected = ref::scene_bounds(mesh);
        const std::size_t n = mesh.triangles.size();
        compute_morton(ctx, dmesh, bounds, 30, keys, values, 0, shape);
        const auto k30 = ctx.download<std::uint32_t>(keys, n, "verify keys");
        compute_morton(ctx, dmesh, bounds, 63, keys, values, 0, shape);
        const auto k63 = ctx.download<std::uint64_t>(keys, n, "verify keys");
        const auto c30 = ref::morton_codes30(mesh, expected);
        const auto c63 = ref::morton_codes63(mesh, expected);
        r.checked += 2 * n + 1;
        const bool box_ok = std::memcmp(&got, &expected, sizeof got) == 0;
        std::size_t wrong = !box_ok;
        for (std::size_t i = 0; i < n; ++i) wrong += (k30[i] != c30[i]) + (k63[i] != c63[i]);
        if (wrong != 0 && r.first_wrong.empty()) {
          r.first_wrong =
              std::string(name) + (box_ok ? ": codes differ" : ": the scene box differs");
        }
        r.wrong += wrong;
      }
    } catch (const Error& e) {
      r.error = e.what();
    }
    add(std::move(r));
  }
}

}  // namespace

std::vector<VerifyResult> verify(Context& context, VerifyScale scale,
                                 const std::function<void(const VerifyResult&)>& each,
                                 VerifyKernels kernels) {
  std::vector<VerifyResult> results;
  auto add = [&](VerifyResult&& r) {
    results.push_back(std::move(r));
    if (each) each(results.back());
  };
  verify_morton(context, scale, add);
  verify_sorts(context, scale, add);
  verify_traces(context, scale, kernels, add);
  return results;
}

}  // namespace clbvh::detail
