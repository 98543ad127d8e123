// `clbvh bench [scenes] [--quick] [files...]`: per scene, builder, traversal, ray kind and
// work-group size, one JSON line with build and trace figures and the agreement with the
// brute-force oracle on a sample of rays. Schema: benchmarks/README.md.
#include "benchmarks/scene_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <glm/glm.hpp>
#include <iostream>
#include <sstream>

#include "benchmarks/rays.hpp"
#include "lib/oracle.hpp"
#include "lib/stackless.hpp"

namespace clbvh::bench {
namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

struct Scene {
  std::string name;
  Mesh mesh;
  bool interior = false;
};

std::string read_gzip(const std::filesystem::path& path) {
  const std::string command = "gzip -dc '" + path.string() + "'";
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) throw Error("cannot run gzip for " + path.string());
  std::string text;
  char buffer[1 << 16];
  std::size_t got = 0;
  while ((got = std::fread(buffer, 1, sizeof buffer, pipe)) > 0) text.append(buffer, got);
  if (pclose(pipe) != 0) throw Error("gzip failed on " + path.string());
  return text;
}

Mesh load_any(const std::filesystem::path& path) {
  if (path.extension() == ".gz") return parse_obj(read_gzip(path), path.string());
  return load_obj(path.string());
}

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
    scenes.push_back({"demo", scenes::demo(), true});
    scenes.push_back({"sphere", scenes::icosphere(args.quick ? 5 : 7), false});
    scenes.push_back({"soup_100k", scenes::random_soup(100000, 1, 0.05f), false});
    scenes.push_back({"teapot_in_stadium", scenes::dense_object_in_room(6, 1000.0f), false});
    const std::filesystem::path shared = args.shared_scenes;
    if (!args.skip_shared && std::filesystem::is_directory(shared)) {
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
        scenes.push_back({name, load_any(f), false});
        if (name == "sponza_dabrovic" || name == "sibenik" || name == "conference") {
          scenes.push_back({name, scenes.back().mesh, true});
        }
      }
    }
  } else {
    for (const auto& f : args.files) scenes.push_back({scene_name(f), load_any(f), false});
  }
  return scenes;
}

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out;
}

// How many sampled rays disagree with the oracle: a different prim (unless both hit at the
// same t, a documented tie), a t that differs, or a different occluded answer.
std::size_t closest_mismatches(const Mesh& mesh, std::span<const Ray> rays,
                               std::span<const Hit> hits, std::size_t sample) {
  std::vector<Ray> picked;
  std::vector<Hit> got;
  const std::size_t step = std::max<std::size_t>(1, rays.size() / sample);
  for (std::size_t i = 0; i < rays.size(); i += step) {
    picked.push_back(rays[i]);
    got.push_back(hits[i]);
  }
  const auto want = ref::trace_brute(mesh, picked);
  std::size_t bad = 0;
  for (std::size_t i = 0; i < picked.size(); ++i) {
    const bool same =
        want[i].prim == got[i].prim && (want[i].prim == kMiss || want[i].t == got[i].t);
    bad += !same;
  }
  return bad;
}

std::size_t any_mismatches(const Mesh& mesh, std::span<const Ray> rays,
                           std::span<const std::uint8_t> got, std::size_t sample) {
  std::vector<Ray> picked;
  std::vector<std::uint8_t> mine;
  const std::size_t step = std::max<std::size_t>(1, rays.size() / sample);
  for (std::size_t i = 0; i < rays.size(); i += step) {
    picked.push_back(rays[i]);
    mine.push_back(got[i]);
  }
  const auto want = ref::occluded_brute(mesh, picked);
  std::size_t bad = 0;
  for (std::size_t i = 0; i < picked.size(); ++i) bad += want[i] != mine[i];
  return bad;
}

}  // namespace

int run_scene_bench(const BenchArgs& args) {
  Context context;
  std::cerr << "device: " << context.device_name() << "\n";
  const std::vector<Scene> scenes = collect_scenes(args);
  const int size = args.quick ? 512 : 1024;
  const int runs = 5;
  const std::size_t sample = args.quick ? 256 : 1024;
  const std::vector<std::size_t> locals =
      args.quick ? std::vector<std::size_t>{0} : std::vector<std::size_t>{16, 64, 256, 0};
  struct BuilderRun {
    const char* name;
    Builder builder;
    bool cluster_sah = false;  // BuildOptions::cluster_sah (Hlbvh)
  };
  const BuilderRun builders[] = {{"apetrei", Builder::Apetrei},
                                 {"hlbvh", Builder::Hlbvh},
                                 {"hlbvh_sah", Builder::Hlbvh, true}};
  std::size_t step = 0;
  const std::size_t steps = scenes.size() * std::size(builders) * locals.size();

  for (const auto& scene : scenes) {
    for (const BuilderRun& builder : builders) {
      const Mesh& mesh = scene.mesh;
      BuildOptions bo;
      bo.builder = builder.builder;
      bo.cluster_sah = builder.cluster_sah;
      Bvh bvh = build(context, mesh, bo);  // warm-up: JIT and buffers
      std::vector<double> total, upload, bounds, codes, sort, tree, top, hash;
      for (int r = 0; r < runs; ++r) {
        bvh = build(context, mesh, bo);
        const auto& s = bvh.stats();
        total.push_back(s.build_ms);
        upload.push_back(s.stages.upload_ms);
        bounds.push_back(s.stages.bounds_ms);
        codes.push_back(s.stages.codes_ms);
        sort.push_back(s.stages.sort_ms);
        tree.push_back(s.stages.build_ms);
        top.push_back(s.stages.top_ms);
        hash.push_back(s.hash_ms);
      }
      const auto& s = bvh.stats();
      const Camera cam = scene.name == "demo" ? demo_camera()
                         : scene.interior     ? interior_camera(mesh)
                                              : framing_camera(mesh);
      const std::vector<Ray> primary = camera_rays(cam, size, size);
      const Aabb box = bounds_of(mesh);
      const float diag = glm::length(box.upper - box.lower);
      const std::vector<Hit> primary_hits = trace(context, bvh, primary);
      const glm::vec3 light =
          0.5f * (box.lower + box.upper) + glm::vec3(0.15f, 0.45f, 0.25f) * (box.upper - box.lower);
      const std::vector<Ray> shadow = shadow_rays(mesh, primary, primary_hits, light, 1e-4f * diag);
      const std::vector<Ray> diffuse =
          diffuse_rays(mesh, primary, primary_hits, INFINITY, 1e-4f * diag, 3);

      for (std::size_t local : locals) {
        ++step;
        std::cerr << "\r[" << step << "/" << steps << "] " << scene.name
                  << (scene.interior ? " (inside)" : "") << ", " << builder.name << ", local "
                  << local << "          " << std::flush;
        // Both traversals, timed in alternation so that their ratio survives a noisy machine.
        struct TraversalRun {
          const char* name;
          Traversal traversal;
          std::size_t state_bytes;  // per work-item, beyond the ray and the closest hit
        } const traversals[] = {
            {"stack", Traversal::Stack, detail::stack_state_bytes(bvh.impl().info.depth)},
            {"stackless", Traversal::Stackless,
             s.stackless_fallback ? detail::stack_state_bytes(bvh.impl().info.depth)
                                  : detail::kStacklessStateBytes}};
        struct Kind {
          const char* name;
          const std::vector<Ray>* rays;
          bool any;
        } kinds[] = {
            {"primary", &primary, false}, {"shadow", &shadow, true}, {"diffuse", &diffuse, false}};
        for (const auto& kind : kinds) {
          std::vector<double> times[2];
          std::vector<Hit> hits[2];
          std::vector<std::uint8_t> occl[2];
          for (int r = 0; r < runs + 1; ++r) {
            for (int t = 0; t < 2; ++t) {
              TraceOptions to;
              to.traversal = traversals[t].traversal;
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
          for (int t = 0; t < 2; ++t) {
            // Work per ray from the statistics variant (a separate, untimed call).
            std::vector<TraversalCounters> counters;
            TraceOptions counted;
            counted.traversal = traversals[t].traversal;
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
            const std::size_t bad = kind.any
                                        ? any_mismatches(mesh, *kind.rays, occl[t], sample)
                                        : closest_mismatches(mesh, *kind.rays, hits[t], sample);
            const double ms = median(times[t]);
            std::ostringstream line;
            line << "{\"bench\":\"scene\",\"device\":\"" << json_escape(context.device_name())
                 << "\",\"scene\":\"" << json_escape(scene.name) << "\",\"view\":\""
                 << (scene.interior ? "inside" : "outside")
                 << "\",\"triangles\":" << mesh.triangles.size() << ",\"builder\":\""
                 << builder.name << "\",\"traversal\":\"" << traversals[t].name
                 << "\",\"stackless_fallback\":" << (s.stackless_fallback ? "true" : "false")
                 << ",\"ray_kind\":\"" << kind.name << "\",\"rays\":" << kind.rays->size()
                 << ",\"wg\":" << local << ",\"morton_bits\":" << s.morton_bits
                 << ",\"build_ms\":" << median(total) << ",\"upload_ms\":" << median(upload)
                 << ",\"bounds_ms\":" << median(bounds) << ",\"codes_ms\":" << median(codes)
                 << ",\"sort_ms\":" << median(sort) << ",\"tree_ms\":" << median(tree)
                 << ",\"top_ms\":" << median(top) << ",\"hash_ms\":" << median(hash)
                 << ",\"hash_bytes\":" << s.hash_bytes << ",\"cluster_count\":" << s.cluster_count
                 << ",\"top_depth\":" << s.top_depth << ",\"sah_cost\":" << s.sah_cost
                 << ",\"nodes\":" << s.nodes << ",\"leaves\":" << s.leaves
                 << ",\"depth\":" << s.depth << ",\"bytes\":" << s.bytes << ",\"bytes_per_tri\":"
                 << static_cast<double>(s.bytes) /
                        static_cast<double>(std::max<std::size_t>(1, mesh.triangles.size()))
                 << ",\"state_bytes\":" << traversals[t].state_bytes
                 << ",\"node_visits_per_ray\":" << visits * per_ray
                 << ",\"triangle_tests_per_ray\":" << tests * per_ray << ",\"trace_ms\":" << ms
                 << ",\"mrays_s\":" << static_cast<double>(kind.rays->size()) / ms / 1e3
                 << ",\"vs_stack\":" << median(times[0]) / ms
                 << ",\"sampled\":" << std::min(sample, kind.rays->size())
                 << ",\"mismatches\":" << bad << "}";
            std::cout << line.str() << std::endl;
          }
        }
      }
    }
  }
  std::cerr << "\n";
  return 0;
}

}  // namespace clbvh::bench
