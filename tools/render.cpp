// `clbvh render [scene.obj]`: the main job. Builds the BVH, renders primary rays with one shadow
// ray per primary hit, writes the shaded image and a heat map of traversal work, and prints a
// report (MRays/s of each ray set counted on its real rays: shadow and diffuse rays exist for
// the primary hits only).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <glm/glm.hpp>
#include <iostream>
#include <string>

#include "benchmarks/rays.hpp"
#include "clbvh/clbvh.hpp"
#include "lib/trace.hpp"
#include "tools/commands.hpp"
#include "tools/image.hpp"

namespace clbvh::tools {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

template <class F>
double median_ms(int runs, F&& f) {
  std::vector<double> times;
  for (int i = 0; i < runs; ++i) {
    const auto start = Clock::now();
    f();
    times.push_back(ms_since(start));
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

struct Options {
  std::string scene;  // empty: the embedded demo scene
  std::string out = "out";
  int width = 1024;
  int height = 1024;
  bool interior = false;
  bool interior_set = false;
  unsigned max_leaf = 0;  // 0: library default
};

Options parse(const std::vector<std::string>& args) {
  Options o;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw Error("clbvh render: " + a + " needs a value");
      return args[++i];
    };
    if (a == "--out") {
      o.out = value();
    } else if (a == "--size") {
      o.width = o.height = std::stoi(value());
    } else if (a == "--inside") {
      o.interior = o.interior_set = true;
    } else if (a == "--outside") {
      o.interior = false;
      o.interior_set = true;
    } else if (a == "--max-leaf") {
      o.max_leaf = static_cast<unsigned>(std::stoul(value()));
    } else if (!a.empty() && a[0] == '-') {
      throw Error("clbvh render: unknown option " + a);
    } else {
      o.scene = a;
    }
  }
  if (o.width < 1 || o.width > 8192) throw Error("clbvh render: --size must be in 1..8192");
  return o;
}

}  // namespace

int run_render(const std::vector<std::string>& args) {
  const Options opt = parse(args);
  const Mesh mesh = opt.scene.empty() ? scenes::demo() : load_obj(opt.scene);
  const bool interior = opt.interior_set ? opt.interior : opt.scene.empty();
  Context context;

  BuildOptions build_options;
  if (opt.max_leaf != 0) build_options.max_leaf_size = opt.max_leaf;
  // Warm up (kernel JIT, buffer allocation), then report the median of 5 warm builds.
  Bvh bvh = build(context, mesh, build_options);
  std::vector<Bvh::Stats> runs;
  for (int i = 0; i < 5; ++i) {
    bvh = build(context, mesh, build_options);
    runs.push_back(bvh.stats());
  }
  std::sort(runs.begin(), runs.end(),
            [](const auto& a, const auto& b) { return a.build_ms < b.build_ms; });
  const Bvh::Stats stats = runs[runs.size() / 2];

  const bench::Camera camera = opt.scene.empty() && !opt.interior_set ? bench::demo_camera()
                               : interior                             ? bench::interior_camera(mesh)
                                                                      : bench::framing_camera(mesh);
  const std::vector<Ray> primary = bench::camera_rays(camera, opt.width, opt.height);
  const Aabb box = bench::bounds_of(mesh);
  const float diag = box.empty() ? 1.0f : glm::length(box.upper - box.lower);
  const float epsilon = 1e-4f * diag;
  const glm::vec3 light = box.empty()
                              ? glm::vec3(0, 10, 0)
                              : 0.5f * (box.lower + box.upper) +
                                    glm::vec3(0.15f, 0.45f, 0.25f) * (box.upper - box.lower);

  // Timed traversals: the plain kernels, warm, medians of 3 calls each.
  std::vector<Hit> hits;
  trace(context, bvh, primary);
  const double primary_ms = median_ms(3, [&] { hits = trace(context, bvh, primary); });
  // Shadow and diffuse rays from the primary hits only (misses stay sky), each with its pixel.
  const bench::SpawnedRays shadow = bench::shadow_rays(mesh, primary, hits, light, epsilon);
  std::vector<std::uint8_t> occluded_of_hit;
  occluded(context, bvh, shadow.rays);
  const double shadow_ms =
      median_ms(3, [&] { occluded_of_hit = occluded(context, bvh, shadow.rays); });
  std::vector<std::uint8_t> shadowed(primary.size(), 0);
  for (std::size_t i = 0; i < shadow.rays.size(); ++i) {
    shadowed[shadow.source[i]] = occluded_of_hit[i];
  }
  const bench::SpawnedRays diffuse = bench::diffuse_rays(mesh, primary, hits, INFINITY, epsilon, 7);
  trace(context, bvh, diffuse.rays);
  const double diffuse_ms = median_ms(3, [&] { trace(context, bvh, diffuse.rays); });

  // The heat map comes from the statistics variant (a separate kernel build).
  std::vector<TraversalCounters> counters;
  TraceOptions counting;
  counting.counters = &counters;
  trace(context, bvh, primary, counting);

  // Shade: Lambert toward the light, darkened in shadow, sky where nothing is hit.
  Image shaded(opt.width, opt.height);
  for (int y = 0; y < opt.height; ++y) {
    for (int x = 0; x < opt.width; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * opt.width + x;
      glm::vec3 color(0.55f, 0.65f, 0.8f);
      if (hits[i].prim != kMiss) {
        const glm::vec3 p = primary[i].origin + hits[i].t * primary[i].dir;
        const glm::vec3 n = bench::facing_normal(mesh, hits[i].prim, primary[i].dir);
        const float lambert = std::max(0.0f, glm::dot(n, glm::normalize(light - p)));
        const float lit = shadowed[i] ? 0.0f : lambert;
        const float base = 0.8f;
        color = glm::vec3(base * (0.18f + 0.82f * lit));
      }
      shaded.set(x, y, color);
    }
  }
  std::uint32_t max_visits = 1;
  for (const auto& c : counters) max_visits = std::max(max_visits, c.node_visits);
  Image heat(opt.width, opt.height);
  for (int y = 0; y < opt.height; ++y) {
    for (int x = 0; x < opt.width; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * opt.width + x;
      heat.set(
          x, y,
          heat_color(static_cast<float>(counters[i].node_visits) / static_cast<float>(max_visits)));
    }
  }
  draw_legend(heat, 0, max_visits, "node visits per ray");

  std::filesystem::create_directories(opt.out);
  const std::string shaded_path = opt.out + "/shaded.png";
  const std::string heat_path = opt.out + "/heatmap.png";
  shaded.write_png(shaded_path);
  heat.write_png(heat_path);

  double visits = 0, tests = 0;
  for (const auto& c : counters) {
    visits += c.node_visits;
    tests += c.triangle_tests;
  }
  const double rays = static_cast<double>(primary.size());
  auto mrays = [](std::size_t count, double ms) {
    return count == 0 || ms <= 0 ? 0.0 : static_cast<double>(count) / ms / 1e3;
  };
  const auto& st = stats.stages;
  std::printf("\nclbvh render: %s\n",
              opt.scene.empty() ? "embedded demo scene" : opt.scene.c_str());
  std::printf("  device           %s (%s)\n", context.device_name().c_str(),
              context.platform_name().c_str());
  std::printf("  triangles        %zu\n", stats.triangles);
  const char* builder = stats.builder == Builder::Hlbvh      ? "HLBVH"
                        : stats.builder == Builder::Implicit ? "Implicit"
                                                             : "Apetrei";
  std::printf("  builder          %s (Auto's choice), SAH collapse to leaves of <= %u\n", builder,
              build_options.max_leaf_size);
  const Traversal traversal = detail::resolve_traversal(context.impl(), TraceOptions{}.traversal);
  const bool implicit = stats.builder == Builder::Implicit;
  const bool wide = stats.width > 2;
  std::printf("  tree width       %u (Auto's choice)%s\n", stats.width,
              stats.wide.compressed ? ", compressed nodes" : "");
  std::printf("  traversal        %s (Auto's choice)\n",
              wide ? "the wide kernels: packets of 8 coherent rays, else one ray per work-item"
              : traversal == Traversal::Stackless ? "stackless (Binder-Keller)"
              : implicit                          ? "stack"
              : detail::stack_width(context.impl(), TraceOptions{}, "render") == 4
                  ? "stack: packets of 8 coherent rays, else one ray with the 4-wide visit"
                  : "stack, binary visit");
  std::printf("  Morton bits      %u (%zu duplicate 30-bit codes)\n", stats.morton_bits,
              stats.duplicate_codes);
  std::printf("  nodes / leaves   %zu / %zu, depth %zu\n", stats.nodes, stats.leaves, stats.depth);
  std::printf("  bytes            %zu (%.1f per triangle)\n", stats.bytes,
              static_cast<double>(stats.bytes) /
                  static_cast<double>(std::max<std::size_t>(1, stats.triangles)));
  std::printf("  SAH cost         %.2f\n", stats.sah_cost);
  std::printf(
      "  build ms         %.2f total (median of 5 warm builds); device stages: upload %.2f, "
      "bounds %.2f, codes %.2f, sort %.2f, tree %.2f, top levels %.2f, wide collapse %.2f",
      stats.build_ms, st.upload_ms, st.bounds_ms, st.codes_ms, st.sort_ms, st.build_ms, st.top_ms,
      st.collapse_ms);
  // An implicit tree needs no stackless hash; the others make it in build() only where
  // Stackless is the traversal that Auto takes (else the first Stackless query makes it).
  if (implicit) {
    std::printf("\n");
  } else if (wide) {
    std::printf(" (no stackless hash: a wide tree has none)\n");
  } else if (traversal == Traversal::Stackless || stats.stackless.hash_ms > 0) {
    std::printf(", stackless hash %.2f\n", stats.stackless.hash_ms);
  } else {
    std::printf(" (no stackless hash: the first Stackless query makes it)\n");
  }
  // Packets::Auto's choice per ray set (one ray per work-item where it says no).
  const auto shape = [&](std::span<const Ray> set) {
    return traversal == Traversal::Stack &&
                   detail::use_packets(context.impl(), bvh.impl(), set, TraceOptions{})
               ? ", packets of 8"
               : "";
  };
  std::printf("  primary          %.2f MRays/s (%zu rays, closest hit, %d x %d%s)\n",
              mrays(primary.size(), primary_ms), primary.size(), opt.width, opt.height,
              shape(primary));
  std::printf("  shadow           %.2f MRays/s (%zu rays, one per primary hit, any hit%s)\n",
              mrays(shadow.rays.size(), shadow_ms), shadow.rays.size(), shape(shadow.rays));
  std::printf("  diffuse          %.2f MRays/s (%zu rays, closest hit, incoherent%s)\n",
              mrays(diffuse.rays.size(), diffuse_ms), diffuse.rays.size(), shape(diffuse.rays));
  std::printf("  traversal work   %.1f node visits, %.1f triangle tests per primary ray (max %u)\n",
              visits / rays, tests / rays, max_visits);
  std::printf("  images           %s, %s\n\n", shaded_path.c_str(), heat_path.c_str());
  return 0;
}

}  // namespace clbvh::tools
