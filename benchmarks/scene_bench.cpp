// `clbvh bench [scenes] [--quick] [files...]`: per scene, builder, traversal, ray kind and
// work-group size, one JSON line with build and trace figures and the agreement with the
// brute-force oracle on a sample of rays. Schema: benchmarks/README.md.
#include "benchmarks/scene_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <glm/glm.hpp>
#include <iostream>
#include <sstream>
#include <thread>

#include "benchmarks/embree_peer.hpp"
#include "benchmarks/measure.hpp"
#include "benchmarks/progress.hpp"
#include "benchmarks/rays.hpp"
#include "benchmarks/tune_bench.hpp"
#include "host/context_impl.hpp"
#include "lib/oracle.hpp"
#include "lib/stackless.hpp"
#include "lib/trace.hpp"
#include "lib/workspace.hpp"

namespace clbvh::bench {
namespace {

struct Scene {
  std::string name;
  Mesh mesh;
  bool interior = false;
};

std::string scene_name(const std::filesystem::path& path) {
  std::string name = path.filename().string();
  for (const char* ext : {".gz", ".obj"}) {
    if (name.size() > std::strlen(ext) && name.ends_with(ext))
      name.resize(name.size() - std::strlen(ext));
  }
  return name;
}

std::vector<Scene> collect_scenes(const BenchArgs& args) {
  std::vector<Scene> scenes;
  if (args.files.empty()) {
    const std::filesystem::path shared = args.shared_scenes;
    const bool have_shared = !args.skip_shared && std::filesystem::is_directory(shared);
    // --quick with the shared scenes: the demo room and the three shared scenes only.
    scenes.push_back({"demo", scenes::demo(), true});
    if (!(args.quick && have_shared)) {
      scenes.push_back({"sphere", scenes::icosphere(args.quick ? 5 : 7), false});
      scenes.push_back({"soup_100k", scenes::random_soup(100000, 1, 0.05f), false});
      scenes.push_back({"teapot_in_stadium", scenes::dense_object_in_room(6, 1000.0f), false});
    }
    if (have_shared) {
      std::vector<std::filesystem::path> files;
      for (const auto& e : std::filesystem::directory_iterator(shared)) {
        const std::string f = e.path().filename().string();
        if (f.ends_with(".obj") || f.ends_with(".obj.gz")) files.push_back(e.path());
      }
      std::sort(files.begin(), files.end());
      for (const auto& f : files) {
        const std::string name = scene_name(f);
        if (args.quick && name != "bunny" && name != "sponza_dabrovic" && name != "sibenik")
          continue;
        std::cerr << "loading " << f.string() << "\n";
        scenes.push_back({name, load_obj(f.string()), false});
        if (name == "sponza_dabrovic" || name == "sibenik" || name == "conference") {
          scenes.push_back({name, scenes.back().mesh, true});
        }
      }
    }
  } else {
    for (const auto& f : args.files) scenes.push_back({scene_name(f), load_obj(f), false});
  }
  return scenes;
}

// How many sampled rays disagree with the oracle: a different prim (unless both hit at the
// same t, a documented tie), a t that differs, or a different occluded answer.
// `want` caches the oracle's answers on the sample (the same rays for every builder and
// traversal of a scene): computed on the first call.
std::size_t closest_mismatches(const Mesh& mesh, std::span<const Ray> rays,
                               std::span<const Hit> hits, std::size_t sample,
                               std::vector<Hit>& want) {
  std::vector<Ray> picked;
  std::vector<Hit> got;
  const std::size_t step = std::max<std::size_t>(1, rays.size() / sample);
  for (std::size_t i = 0; i < rays.size(); i += step) {
    picked.push_back(rays[i]);
    got.push_back(hits[i]);
  }
  if (want.size() != picked.size()) want = ref::trace_brute(mesh, picked);
  std::size_t bad = 0;
  for (std::size_t i = 0; i < picked.size(); ++i) {
    const bool same =
        want[i].prim == got[i].prim && (want[i].prim == kMiss || want[i].t == got[i].t);
    bad += !same;
  }
  return bad;
}

std::size_t any_mismatches(const Mesh& mesh, std::span<const Ray> rays,
                           std::span<const std::uint8_t> got, std::size_t sample,
                           std::vector<std::uint8_t>& want) {
  std::vector<Ray> picked;
  std::vector<std::uint8_t> mine;
  const std::size_t step = std::max<std::size_t>(1, rays.size() / sample);
  for (std::size_t i = 0; i < rays.size(); i += step) {
    picked.push_back(rays[i]);
    mine.push_back(got[i]);
  }
  if (want.size() != picked.size()) want = ref::occluded_brute(mesh, picked);
  std::size_t bad = 0;
  for (std::size_t i = 0; i < picked.size(); ++i) bad += want[i] != mine[i];
  return bad;
}

// The machine the figures come from, for the charts and the README: device, cores, load.
std::string machine_line(Context& context, const char* when) {
  double load[3] = {0, 0, 0};
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf %lf %lf", &load[0], &load[1], &load[2]) != 3) load[0] = -1;
    std::fclose(f);
  }
  std::string cpu = "unknown";
  if (FILE* f = std::fopen("/proc/cpuinfo", "r")) {
    char line[512];
    while (std::fgets(line, sizeof line, f)) {
      if (std::strncmp(line, "model name", 10) == 0) {
        const char* colon = std::strchr(line, ':');
        cpu = colon ? std::string(colon + 2) : std::string(line);
        while (!cpu.empty() && (cpu.back() == '\n' || cpu.back() == ' ')) cpu.pop_back();
        break;
      }
    }
    std::fclose(f);
  }
  const std::time_t now = std::time(nullptr);
  char date[32];
  std::strftime(date, sizeof date, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  std::ostringstream out;
  out << "{\"bench\":\"machine\",\"when\":\"" << when << "\",\"date\":\"" << date
      << "\",\"device\":\"" << json_escape(context.device_name()) << "\",\"platform\":\""
      << json_escape(context.platform_name()) << "\",\"cpu\":\"" << json_escape(cpu)
      << "\",\"hardware_threads\":" << std::thread::hardware_concurrency()
      << ",\"loadavg_1m\":" << load[0] << ",\"loadavg_5m\":" << load[1] << ",\"tuning\":\""
      << json_escape(context.impl().tuning_loaded() ? context.impl().tuning_path() : "defaults")
      << "\",\"embree\":\"" << json_escape(embree_version()) << "\",\"clbvh\":\"" << version()
      << "\"}";
  return out.str();
}

}  // namespace

int run_scene_bench(const BenchArgs& args) {
  Context context;
  std::cerr << "device: " << context.device_name() << "\n";
  std::cout << machine_line(context, "start") << std::endl;
  const std::vector<Scene> scenes = collect_scenes(args);
  const int size = args.quick ? 256 : 1024;
  const int runs = 5;
  const std::size_t sample = args.quick ? 256 : 1024;
  const std::vector<std::size_t> locals =
      args.quick ? std::vector<std::size_t>{0} : std::vector<std::size_t>{16, 64, 256, 0};
  struct BuilderRun {
    const char* name;
    Builder builder;
    unsigned implicit_leaf_size = 0;  // Implicit: BuildOptions::implicit.leaf_size (0: auto)
    bool cluster_sah = false;         // Hlbvh: BuildOptions::hlbvh.cluster_sah
    bool quantize = false;            // Implicit: BuildOptions::implicit.quantize
    unsigned width = 2;               // BuildOptions::width: 2 (binary), 4 or 8
  };
  // The binary trees of every builder, the wide trees (widths 4 and 8) of the explicit ones,
  // Implicit at every leaf size, and at the size it picks by itself with exact boxes (its
  // default) and quantised; --quick keeps the three builders' binary defaults, HLBVH's
  // cluster_sah, Implicit's quantised boxes and Apetrei's and HLBVH's wide trees, so that
  // --quick finishes in a few minutes.
  const BuilderRun all_builders[] = {{"apetrei", Builder::Apetrei},
                                     {"hlbvh", Builder::Hlbvh},
                                     {"implicit", Builder::Implicit, 0},
                                     {"hlbvh_sah", Builder::Hlbvh, 0, true},
                                     {"implicit_quantized", Builder::Implicit, 0, false, true},
                                     {"apetrei", Builder::Apetrei, 0, false, false, 4},
                                     {"apetrei", Builder::Apetrei, 0, false, false, 8},
                                     {"hlbvh", Builder::Hlbvh, 0, false, false, 4},
                                     {"hlbvh", Builder::Hlbvh, 0, false, false, 8},
                                     {"hlbvh_sah", Builder::Hlbvh, 0, true, false, 4},
                                     {"hlbvh_sah", Builder::Hlbvh, 0, true, false, 8},
                                     {"implicit", Builder::Implicit, 1},
                                     {"implicit", Builder::Implicit, 2},
                                     {"implicit", Builder::Implicit, 4},
                                     {"implicit", Builder::Implicit, 8}};
  const std::span<const BuilderRun> builders(all_builders,
                                             args.quick ? 8 : std::size(all_builders));
  Progress progress(scenes.size() * builders.size() * locals.size(), "bench ");

  if (!embree_available()) {
    std::cerr << embree_version() << ": the Embree peer is skipped\n";
    std::cout << "{\"bench\":\"embree\",\"available\":false,\"embree\":\"" << embree_version()
              << "\"}" << std::endl;
  }
  for (const auto& scene : scenes) {
    const Mesh& mesh = scene.mesh;
    // The scene's rays, the same for every builder and for Embree: camera rays, then one shadow
    // and one diffuse ray per primary hit on the default build (stack traversal; misses spawn
    // nothing, so every set holds real rays only), whose answers on all three are the
    // reference Embree is compared with.
    const Camera cam = scene.name == "demo" ? demo_camera()
                       : scene.interior     ? interior_camera(mesh)
                                            : framing_camera(mesh);
    const std::vector<Ray> primary = camera_rays(cam, size, size);
    const Aabb box = bounds_of(mesh);
    const float diag = glm::length(box.upper - box.lower);
    TraceOptions reference_options;
    reference_options.traversal = Traversal::Stack;
    const Bvh reference = build(context, mesh);
    const std::vector<Hit> primary_hits = trace(context, reference, primary, reference_options);
    const glm::vec3 light =
        0.5f * (box.lower + box.upper) + glm::vec3(0.15f, 0.45f, 0.25f) * (box.upper - box.lower);
    const std::size_t primary_hit_count = static_cast<std::size_t>(std::count_if(
        primary_hits.begin(), primary_hits.end(), [](const Hit& h) { return h.prim != kMiss; }));
    const std::vector<Ray> shadow =
        shadow_rays(mesh, primary, primary_hits, light, 1e-4f * diag).rays;
    const std::vector<Ray> diffuse =
        diffuse_rays(mesh, primary, primary_hits, INFINITY, 1e-4f * diag, 3).rays;
    const std::vector<std::uint8_t> shadow_ref =
        occluded(context, reference, shadow, reference_options);
    const std::vector<Hit> diffuse_ref = trace(context, reference, diffuse, reference_options);
    const PeerRays sets[] = {{"primary", primary, false, primary_hits, {}},
                             {"shadow", shadow, true, {}, shadow_ref},
                             {"diffuse", diffuse, false, diffuse_ref, {}}};
    const std::string scene_head = "\"device\":\"" + json_escape(context.device_name()) +
                                   "\",\"scene\":\"" + json_escape(scene.name) + "\",\"view\":\"" +
                                   (scene.interior ? "inside" : "outside") +
                                   "\",\"triangles\":" + std::to_string(mesh.triangles.size()) +
                                   ",\"primary_hits\":" + std::to_string(primary_hit_count);
    if (embree_available()) {
      progress.draw(scene.name + (scene.interior ? " (inside)" : "") + ": Embree LOW/MEDIUM/HIGH");
    }
    const PeerFigures peer = run_embree_peer("{\"bench\":\"embree\"," + scene_head, mesh, sets,
                                             runs, BuildOptions{}.max_leaf_size, std::cout);
    const int medium = static_cast<int>(EmbreeQuality::Medium);
    auto ratio = [&](double ours, double theirs) {
      return peer.available && theirs > 0 ? std::to_string(ours / theirs) : std::string("null");
    };
    auto value = [&](double v) { return peer.available ? std::to_string(v) : std::string("null"); };
    std::vector<Hit> oracle_closest[3];
    std::vector<std::uint8_t> oracle_any[3];

    // Builder::Auto with the default options: which builder it picks for this scene, and its
    // build time as a cross-check (the picked builder's build: the duplicate count runs for
    // every 30-bit build). The charts draw Auto's time to image as the picked builder's curve
    // (benchmarks/plot.py); an HLBVH pick names the bench row with the default cluster_sah.
    // Also its pick when told the largest ray count it builds for few rays (rays_per_build
    // = triangles / 8, the rule's limit): the charts use that pick up to `few_rays_limit`.
    {
      auto name_of = [](Builder b) {
        return b == Builder::Hlbvh      ? (BuildOptions{}.hlbvh.cluster_sah ? "hlbvh_sah" : "hlbvh")
               : b == Builder::Implicit ? "implicit"
                                        : "apetrei";
      };
      auto timed = [&](const BuildOptions& options, std::vector<double>& ms) {
        Bvh picked = build(context, mesh, options);  // warm-up
        for (int r = 0; r < runs; ++r) {
          picked = build(context, mesh, options);
          ms.push_back(picked.stats().build_ms);
        }
        return picked.stats();
      };
      std::vector<double> auto_ms, few_ms;
      const Bvh::Stats plain = timed(BuildOptions{}, auto_ms);
      BuildOptions few;
      few.rays_per_build = std::max<std::uint64_t>(1, mesh.triangles.size() / 8);
      const Bvh::Stats told = timed(few, few_ms);
      std::cout << "{\"bench\":\"auto\"," << scene_head << ",\"picked\":\""
                << name_of(plain.builder) << "\",\"width\":" << plain.width
                << ",\"morton_bits\":" << plain.morton_bits << ",\"build_ms\":" << median(auto_ms)
                << ",\"build_ms_min\":" << *std::min_element(auto_ms.begin(), auto_ms.end())
                << ",\"build_ms_max\":" << *std::max_element(auto_ms.begin(), auto_ms.end())
                << ",\"few_rays_limit\":" << few.rays_per_build << ",\"picked_few\":\""
                << name_of(told.builder) << "\",\"build_ms_few\":" << median(few_ms) << "}"
                << std::endl;
    }

    for (const BuilderRun& builder : builders) {
      BuildOptions bo;
      bo.builder = builder.builder;
      bo.implicit.leaf_size = builder.implicit_leaf_size;
      bo.hlbvh.cluster_sah = builder.cluster_sah;
      bo.implicit.quantize = builder.quantize;
      bo.width = builder.width;
      Bvh bvh = build(context, mesh, bo);  // warm-up: JIT and buffers
      std::vector<double> total, upload, bounds, codes, sort, tree, top, hash;
      for (int r = 0; r < runs; ++r) {
        bvh = build(context, mesh, bo);
        // The stackless hash, which build() leaves to the first Stackless query on CPU
        // devices: made here, outside build_ms, so that hash_ms is reported on every device.
        detail::ensure_stackless_hash(context.impl(), detail::workspace(context.impl()),
                                      bvh.impl());
        const auto& s = bvh.stats();
        total.push_back(s.build_ms);
        upload.push_back(s.stages.upload_ms);
        bounds.push_back(s.stages.bounds_ms);
        codes.push_back(s.stages.codes_ms);
        sort.push_back(s.stages.sort_ms);
        tree.push_back(s.stages.build_ms);
        top.push_back(s.stages.top_ms);
        hash.push_back(s.stackless.hash_ms);
      }
      const auto& s = bvh.stats();

      for (std::size_t local : locals) {
        progress.step(
            scene.name + (scene.interior ? " (inside)" : "") + ", " + builder.name +
            (builder.builder == Builder::Implicit
                 ? " leaf " + std::to_string(builder.implicit_leaf_size)
                 : std::string()) +
            (builder.width > 2 ? " width " + std::to_string(builder.width) : std::string()) +
            ", local " + std::to_string(local));
        // The traversals, timed in alternation so that their ratios survive a noisy machine.
        // "stack" is the Stack kernel one ray per work-item with the device's default visit
        // (4-wide on CPUs), "stack2" the binary visit (TraceOptions::stack_width 2; on implicit
        // trees, which have one visit, the same kernel as "stack"), "packet" the Stack kernel
        // in packets of 8 rays (Packets::On; not on implicit trees, which have no packet
        // kernel). The library's default (Packets::Auto) is one of "stack" and "packet". On a
        // wide tree "stack" and "packet" are kernels/trace/wide.cl and wide_packet.cl, and
        // "stack2" and "stackless" would run "stack"'s kernel again: they are left out.
        const std::uint32_t depth = bvh.impl().info.depth;
        const unsigned width = detail::stack_width(context.impl(), TraceOptions{}, "bench");
        const bool explicit_tree = bvh.impl().binary() != nullptr;
        const bool wide_tree = bvh.impl().wide() != nullptr;
        // The wide kernels' stack: (child word, entry) pairs, trace/wide.cl.
        const std::size_t wide_state =
            8 + 8 * std::size_t{detail::stack_size_wide_tree(depth, std::max(4u, s.width))};
        struct TraversalRun {
          const char* name;
          Traversal traversal;
          unsigned stack_width;
          Packets packets;
          std::size_t state_bytes;  // per ray, beyond the ray and the closest hit
        } const traversals[] = {
            {"stack", Traversal::Stack, 0, Packets::Off,
             wide_tree ? wide_state : detail::stack_state_bytes(depth, explicit_tree ? width : 2)},
            {"stack2", Traversal::Stack, 2, Packets::Off, detail::stack_state_bytes(depth, 2)},
            {"packet", Traversal::Stack, 0, Packets::On,
             (wide_tree ? wide_state : detail::stack_state_bytes(depth, 2) * 2) /
                 detail::kPacketRays},
            {"stackless", Traversal::Stackless, 0, Packets::Off,
             s.stackless.fallback ? detail::stack_state_bytes(depth, explicit_tree ? width : 2)
                                  : detail::kStacklessStateBytes}};
        struct Kind {
          const char* name;
          const std::vector<Ray>* rays;
          bool any;
        } kinds[] = {
            {"primary", &primary, false}, {"shadow", &shadow, true}, {"diffuse", &diffuse, false}};
        for (std::size_t ki = 0; ki < std::size(kinds); ++ki) {
          const Kind& kind = kinds[ki];
          // What Packets::Auto takes for these rays on this device (one answer per ray kind).
          const bool packets_auto =
              (explicit_tree || wide_tree) &&
              detail::use_packets(context.impl(), bvh.impl(), *kind.rays, TraceOptions{});
          constexpr int kTraversals = static_cast<int>(sizeof traversals / sizeof traversals[0]);
          std::vector<double> times[kTraversals];
          std::vector<Hit> hits[kTraversals];
          std::vector<std::uint8_t> occl[kTraversals];
          const auto skipped = [&](int t) {
            if (wide_tree) {
              return traversals[t].stack_width == 2 ||
                     traversals[t].traversal == Traversal::Stackless;
            }
            return !explicit_tree &&
                   (traversals[t].stack_width == 2 || traversals[t].packets == Packets::On);
          };
          for (int r = 0; r < runs + 1; ++r) {
            for (int t = 0; t < kTraversals; ++t) {
              if (skipped(t)) continue;
              TraceOptions to;
              to.traversal = traversals[t].traversal;
              to.stack_width = traversals[t].stack_width;
              to.packets = traversals[t].packets;
              to.local_size = local;
              const auto start = Clock::now();
              if (kind.any) {
                occl[t] = occluded(context, bvh, *kind.rays, to);
              } else {
                hits[t] = trace(context, bvh, *kind.rays, to);
              }
              if (r > 0) times[t].push_back(ms_since(start));  // the first call is the warm-up
            }
          }
          for (int t = 0; t < kTraversals; ++t) {
            if (skipped(t)) continue;
            // Work per ray from the statistics variant (a separate, untimed call).
            std::vector<TraversalCounters> counters;
            TraceOptions counted;
            counted.traversal = traversals[t].traversal;
            // The packet kernel has no statistics variant: "packet" reports the binary visit's
            // work per ray (a packet visits at least the nodes of each of its rays).
            counted.stack_width =
                traversals[t].packets == Packets::On ? 2u : traversals[t].stack_width;
            counted.local_size = local;
            counted.counters = &counters;
            if (kind.any) {
              occluded(context, bvh, *kind.rays, counted);
            } else {
              trace(context, bvh, *kind.rays, counted);
            }
            double visits = 0, tests = 0;
            for (const TraversalCounters& c : counters) {
              visits += c.node_visits;
              tests += c.triangle_tests;
            }
            const double per_ray =
                1.0 / static_cast<double>(std::max<std::size_t>(1, counters.size()));
            const std::size_t bad =
                kind.any
                    ? any_mismatches(mesh, *kind.rays, occl[t], sample, oracle_any[ki])
                    : closest_mismatches(mesh, *kind.rays, hits[t], sample, oracle_closest[ki]);
            const double ms = median(times[t]);
            const double mrays = ms > 0 ? static_cast<double>(kind.rays->size()) / ms / 1e3 : 0.0;
            const double embree1 = peer.available ? peer.mrays_s[medium][ki] : 0.0;
            const double embree16 = peer.available ? peer.mrays16_s[medium][ki] : 0.0;
            std::size_t hit_count = 0;
            for (std::size_t i = 0; i < kind.rays->size(); ++i) {
              hit_count += kind.any ? occl[t][i] != 0 : hits[t][i].prim != kMiss;
            }
            std::ostringstream line;
            line << "{\"bench\":\"scene\"," << scene_head << ",\"builder\":\"" << builder.name
                 << "\",\"width\":" << s.width << ",\"implicit_leaf_size\":" << s.implicit.leaf_size
                 << ",\"implicit_auto\":"
                 << (builder.builder == Builder::Implicit && builder.implicit_leaf_size == 0
                         ? "true"
                         : "false")
                 << ",\"implicit_quantized\":" << (s.implicit.quantized ? "true" : "false")
                 << ",\"traversal\":\"" << traversals[t].name
                 << "\",\"stackless_fallback\":" << (s.stackless.fallback ? "true" : "false")
                 << ",\"packets_auto\":" << (packets_auto ? "true" : "false") << ",\"ray_kind\":\""
                 << kind.name << "\",\"rays\":" << kind.rays->size() << ",\"hits\":" << hit_count
                 << ",\"wg\":" << local << ",\"morton_bits\":" << s.morton_bits
                 << ",\"build_ms\":" << median(total) << ",\"upload_ms\":" << median(upload)
                 << ",\"bounds_ms\":" << median(bounds) << ",\"codes_ms\":" << median(codes)
                 << ",\"sort_ms\":" << median(sort) << ",\"tree_ms\":" << median(tree)
                 << ",\"top_ms\":" << median(top) << ",\"hash_ms\":" << median(hash)
                 << ",\"hash_bytes\":" << s.stackless.hash_bytes
                 << ",\"cluster_bits\":" << s.hlbvh.cluster_bits
                 << ",\"cluster_count\":" << s.hlbvh.cluster_count
                 << ",\"top_depth\":" << s.hlbvh.top_depth << ",\"sah_cost\":" << s.sah_cost
                 << ",\"nodes\":" << s.nodes << ",\"leaves\":" << s.leaves
                 << ",\"depth\":" << s.depth << ",\"bytes\":" << s.bytes << ",\"bytes_per_tri\":"
                 << static_cast<double>(s.bytes) /
                        static_cast<double>(std::max<std::size_t>(1, mesh.triangles.size()))
                 << ",\"state_bytes\":" << traversals[t].state_bytes
                 << ",\"node_visits_per_ray\":" << visits * per_ray
                 << ",\"triangle_tests_per_ray\":" << tests * per_ray << ",\"trace_ms\":" << ms
                 << ",\"mrays_s\":" << mrays << ",\"vs_stack\":" << median(times[0]) / ms
                 << ",\"sampled\":" << std::min(sample, kind.rays->size())
                 << ",\"mismatches\":" << bad
                 << ",\"tuned\":" << (context.impl().tuning_loaded() ? "true" : "false")
                 << ",\"embree_medium_build_ms\":" << value(peer.build_ms[medium].median)
                 << ",\"build_vs_embree\":" << ratio(median(total), peer.build_ms[medium].median)
                 << ",\"embree_medium_sah\":" << value(peer.sah_cost[medium])
                 << ",\"sah_vs_embree\":" << ratio(s.sah_cost, peer.sah_cost[medium])
                 << ",\"embree_medium_mrays_s\":" << value(embree1)
                 << ",\"mrays_vs_embree\":" << ratio(mrays, embree1)
                 << ",\"embree_medium_mrays16_s\":" << value(embree16)
                 << ",\"mrays_vs_embree16\":" << ratio(mrays, embree16)
                 << ",\"build_ms_min\":" << *std::min_element(total.begin(), total.end())
                 << ",\"build_ms_max\":" << *std::max_element(total.begin(), total.end())
                 << ",\"trace_ms_min\":" << *std::min_element(times[t].begin(), times[t].end())
                 << ",\"trace_ms_max\":" << *std::max_element(times[t].begin(), times[t].end())
                 << "}";
            std::cout << line.str() << std::endl;
          }
        }
      }
    }
  }
  std::cerr << "\n";
  std::cout << machine_line(context, "end") << std::endl;
  if (args.sweep) {
    // The work-group sweep on the same device: defaults against every size, and the tuned
    // table against the defaults (written to the tuning file only by `clbvh tune`).
    TuneArgs t;
    t.quick = args.quick;
    t.shared_scenes = args.skip_shared ? std::string() : args.shared_scenes;
    t.write = false;
    if (args.quick) {
      t.only = {"morton_codes30",     "radix_sort_pass",        "apetrei_build",
                "traverse_bk_keys",   "traverse_stack_closest", "traverse_stack_any",
                "traverse_bk_closest"};
    }
    run_tune(t);
  }
  return 0;
}

}  // namespace clbvh::bench
