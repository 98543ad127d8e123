// `clbvh bench build`: every builder over the same scenes, builds interleaved round by round
// (with Embree's LOW and MEDIUM builds in every round where Embree is linked), one JSON line per
// (scene, builder). Schema: benchmarks/README.md.
#include "benchmarks/build_bench.hpp"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <memory>
#include <sstream>

#include "benchmarks/embree_peer.hpp"
#include "benchmarks/measure.hpp"
#include "clbvh/clbvh.hpp"
#include "host/bvh_impl.hpp"
#include "lib/stackless.hpp"
#include "lib/workspace.hpp"

namespace clbvh::bench {
namespace {

struct BuilderRun {
  const char* name;
  Builder builder;
  unsigned implicit_leaf_size;  // Implicit: BuildOptions::implicit.leaf_size (0: auto)
  bool quantize = false;        // Implicit: BuildOptions::implicit.quantize
  bool cluster_sah = false;     // Hlbvh: BuildOptions::hlbvh.cluster_sah
};

// HLBVH default and cluster_sah; Implicit with exact boxes at every leaf size, and quantised at
// auto and at leaf size 1.
constexpr BuilderRun kBuilders[] = {{"apetrei", Builder::Apetrei, 0},
                                    {"hlbvh", Builder::Hlbvh, 0},
                                    {"hlbvh_sah", Builder::Hlbvh, 0, false, true},
                                    {"implicit", Builder::Implicit, 0},
                                    {"implicit", Builder::Implicit, 1},
                                    {"implicit", Builder::Implicit, 2},
                                    {"implicit", Builder::Implicit, 4},
                                    {"implicit", Builder::Implicit, 8},
                                    {"implicit_quantized", Builder::Implicit, 0, true},
                                    {"implicit_quantized", Builder::Implicit, 1, true}};
constexpr std::size_t kCount = std::size(kBuilders);

}  // namespace

int run_build_bench(const std::vector<std::string>& args) {
  int runs = 9;
  std::vector<std::pair<std::string, Mesh>> scenes;
  std::vector<std::string> files;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--runs" && i + 1 < args.size()) {
      runs = std::max(1, std::atoi(args[++i].c_str()));
    } else if (a == "--soup" && i + 1 < args.size()) {
      const auto n = static_cast<std::size_t>(std::strtoull(args[++i].c_str(), nullptr, 10));
      scenes.emplace_back("soup_" + std::to_string(n), scenes::random_soup(n, 1, 0.05f));
    } else if (!a.empty() && a[0] == '-') {
      std::cerr << "clbvh bench build: unknown option " << a
                << "\nusage: clbvh bench build [--runs R] [--soup N]... [file.obj...]\n";
      return 2;
    } else {
      files.push_back(a);
    }
  }
  for (const std::string& f : files) {
    std::string name = f.substr(f.find_last_of('/') + 1);
    for (const char* ext : {".gz", ".obj"}) {
      if (name.size() > std::strlen(ext) && name.ends_with(ext))
        name.resize(name.size() - std::strlen(ext));
    }
    scenes.emplace_back(name, load_obj(f));
  }
  if (scenes.empty()) scenes.emplace_back("soup_1048576", scenes::random_soup(1u << 20, 1, 0.05f));

  Context context;
  std::cerr << "device: " << context.device_name() << "\n";
  for (const auto& [name, mesh] : scenes) {
    BuildOptions options[kCount];
    for (std::size_t b = 0; b < kCount; ++b) {
      options[b].builder = kBuilders[b].builder;
      options[b].implicit.leaf_size = kBuilders[b].implicit_leaf_size;
      options[b].implicit.quantize = kBuilders[b].quantize;
      options[b].hlbvh.cluster_sah = kBuilders[b].cluster_sah;
      build(context, mesh, options[b]);  // warm-up: JIT and buffers
    }
    // Embree's fresh LOW and MEDIUM builds in the same rounds: the ratios to them are taken
    // round by round, so that a noisy machine slows both sides of each ratio alike.
    std::unique_ptr<EmbreePeer> peer;
    if (embree_available()) {
      peer = std::make_unique<EmbreePeer>(mesh);
      peer->build(EmbreeQuality::Low, 1);  // warm-up: Embree's threads and allocator
      peer->build(EmbreeQuality::Medium, 1);
    }
    std::vector<double> total[kCount], sort[kCount], codes[kCount], bounds[kCount], upload[kCount],
        tree[kCount], top[kCount], hash[kCount], tree_ratio[kCount], total_ratio[kCount],
        vs_low[kCount], vs_medium[kCount], embree_low, embree_medium;
    Bvh::Stats stats[kCount];
    for (int r = 0; r < runs; ++r) {
      std::cerr << "\r" << name << ": round " << r + 1 << "/" << runs << "   " << std::flush;
      if (peer) {
        embree_low.push_back(peer->build(EmbreeQuality::Low, 1).median);
        embree_medium.push_back(peer->build(EmbreeQuality::Medium, 1).median);
      }
      for (std::size_t b = 0; b < kCount; ++b) {
        const Bvh bvh = build(context, mesh, options[b]);
        // The stackless hash, left by build() to the first Stackless query on CPU devices:
        // made here, outside build_ms, so that hash_ms is reported on every device.
        detail::ensure_stackless_hash(context.impl(), detail::workspace(context.impl()),
                                      bvh.impl());
        const Bvh::Stats& s = bvh.stats();
        stats[b] = s;
        total[b].push_back(s.build_ms);
        upload[b].push_back(s.stages.upload_ms);
        bounds[b].push_back(s.stages.bounds_ms);
        codes[b].push_back(s.stages.codes_ms);
        sort[b].push_back(s.stages.sort_ms);
        tree[b].push_back(s.stages.build_ms);
        top[b].push_back(s.stages.top_ms);
        hash[b].push_back(s.stackless.hash_ms);
        tree_ratio[b].push_back(tree[0].back() / s.stages.build_ms);
        total_ratio[b].push_back(total[0].back() / s.build_ms);
        if (peer) {
          vs_low[b].push_back(s.build_ms / embree_low.back());
          vs_medium[b].push_back(s.build_ms / embree_medium.back());
        }
      }
    }
    std::cerr << "\n";
    for (std::size_t b = 0; b < kCount; ++b) {
      const Bvh::Stats& s = stats[b];
      std::ostringstream line;
      line << "{\"bench\":\"build\",\"device\":\"" << context.device_name() << "\",\"scene\":\""
           << name << "\",\"triangles\":" << mesh.triangles.size() << ",\"builder\":\""
           << kBuilders[b].name << "\",\"implicit_leaf_size\":" << s.implicit.leaf_size
           << ",\"implicit_auto\":"
           << (kBuilders[b].builder == Builder::Implicit && kBuilders[b].implicit_leaf_size == 0
                   ? "true"
                   : "false")
           << ",\"implicit_quantized\":" << (s.implicit.quantized ? "true" : "false")
           << ",\"runs\":" << runs << ",\"morton_bits\":" << s.morton_bits
           << ",\"build_ms\":" << median(total[b]) << ",\"upload_ms\":" << median(upload[b])
           << ",\"bounds_ms\":" << median(bounds[b]) << ",\"codes_ms\":" << median(codes[b])
           << ",\"sort_ms\":" << median(sort[b]) << ",\"tree_ms\":" << median(tree[b])
           << ",\"top_ms\":" << median(top[b]) << ",\"hash_ms\":" << median(hash[b])
           << ",\"tree_speedup_vs_apetrei\":" << median(tree_ratio[b])
           << ",\"build_speedup_vs_apetrei\":" << median(total_ratio[b]);
      if (peer) {
        line << ",\"embree_low_ms\":" << median(embree_low)
             << ",\"embree_medium_ms\":" << median(embree_medium)
             << ",\"build_vs_embree_low\":" << median(vs_low[b])
             << ",\"build_vs_embree_medium\":" << median(vs_medium[b]);
      }
      line << ",\"cluster_bits\":" << s.hlbvh.cluster_bits
           << ",\"cluster_count\":" << s.hlbvh.cluster_count << ",\"sah_cost\":" << s.sah_cost
           << ",\"nodes\":" << s.nodes << ",\"leaves\":" << s.leaves << ",\"depth\":" << s.depth
           << ",\"bytes\":" << s.bytes << ",\"bytes_per_tri\":"
           << static_cast<double>(s.bytes) /
                  static_cast<double>(std::max<std::size_t>(1, mesh.triangles.size()))
           << "}";
      std::cout << line.str() << std::endl;
    }
  }
  return 0;
}

}  // namespace clbvh::bench
