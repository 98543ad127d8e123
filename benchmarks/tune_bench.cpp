// `clbvh tune`: the work-group sweep (see tune_bench.hpp; schema in benchmarks/README.md).
#include "benchmarks/tune_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <glm/glm.hpp>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>

#include "benchmarks/embree_peer.hpp"  // Spread
#include "benchmarks/measure.hpp"
#include "benchmarks/progress.hpp"
#include "benchmarks/rays.hpp"
#include "host/context_impl.hpp"
#include "lib/build.hpp"  // HlbvhLaunch, kApetreiMaxLocal

namespace clbvh::bench {
namespace {

// What runs a kernel: a build of the tuning mesh with some options, or a query on its tree.
enum class Work {
  BuildAuto,
  Apetrei30,
  Apetrei63,
  Hlbvh,
  HlbvhLevels,
  StacklessHash,
  Implicit,
  WideCompress,
  TraceStack,
  OccludedStack,
  TracePacket,
  OccludedPacket,
  TraceImplicit,
  OccludedImplicit,
  TraceBk,
  OccludedBk,
  TraceWide,
  OccludedWide
};

const char* work_name(Work w) {
  switch (w) {
    case Work::BuildAuto:
      return "build_auto";
    case Work::Apetrei30:
      return "build_apetrei30";
    case Work::Apetrei63:
      return "build_apetrei63";
    case Work::Hlbvh:
      return "build_hlbvh";
    case Work::HlbvhLevels:
      return "build_hlbvh_levels";
    case Work::StacklessHash:
      return "build_stackless_hash";
    case Work::Implicit:
      return "build_implicit";
    case Work::WideCompress:
      return "build_wide8_compress_refit";
    case Work::TraceStack:
      return "trace_stack";
    case Work::OccludedStack:
      return "occluded_stack";
    case Work::TracePacket:
      return "trace_packet";
    case Work::OccludedPacket:
      return "occluded_packet";
    case Work::TraceImplicit:
      return "trace_implicit";
    case Work::OccludedImplicit:
      return "occluded_implicit";
    case Work::TraceBk:
      return "trace_stackless";
    case Work::OccludedBk:
      return "occluded_stackless";
    case Work::TraceWide:
      return "trace_wide";
    case Work::OccludedWide:
      return "occluded_wide";
  }
  return "?";
}

bool is_query(Work w) { return w >= Work::TraceStack; }

struct SweepKernel {
  const char* key;              // the table key the call site asks ContextImpl::local_size for
  const char* file;             // kernels/<file> holding `kernel`
  const char* kernel;           // the kernel whose CL_KERNEL_WORK_GROUP_SIZE bounds the sweep
  Work work;                    // what runs it
  bool runtime_ok;              // the call site accepts NULL (kRuntimeLocal)
  const char* timed = nullptr;  // ','-separated prefixes of the kernel names timed (default: key)
  std::size_t cpu_cap = 0;      // the call site's own cap with the cpu kernel shape (0: none)
  std::size_t non_gpu_cap = 0;  // the call site's own cap on devices other than GPUs (0: none)
};

// Every kernel the library launches with a tunable size. Adding one is one line here (and the
// ContextImpl::local_size call at its launch site), with a Work value that runs it: a kernel
// that does not run in its workload is reported and left at its default.
const SweepKernel kSweep[] = {
    {"morton_bounds_partial", "build/bounds.cl", "morton_bounds_partial", Work::Apetrei30, false},
    {"morton_bounds_final", "build/bounds.cl", "morton_bounds_final", Work::Apetrei30, false},
    {"morton_codes30", "build/morton.cl", "morton_codes30", Work::Apetrei30, true},
    {"morton_codes63", "build/morton.cl", "morton_codes63", Work::Apetrei63, true},
    {"morton_count_duplicates", "build/morton.cl", "morton_count_duplicates", Work::BuildAuto,
     true},
    {"radix_sort_pass", "build/radix_sort.cl", "radix_sort_cpu_count32", Work::Apetrei30, false,
     "radix_sort_cpu_count,radix_sort_cpu_scatter,radix_sort_cpu_buckets,radix_sort_gpu_count,"
     "radix_sort_gpu_scatter",
     16},
    {"radix_sort_scan", "build/scan.cl", "radix_sort_scan", Work::Apetrei30, false},
    {"morton_gather_triangles", "build/gather.cl", "morton_gather_triangles", Work::Apetrei30,
     true},
    {"apetrei_build", "build/apetrei.cl", "apetrei_build", Work::Apetrei30, true, nullptr, 0,
     detail::kApetreiMaxLocal},
    {"hlbvh_count_boundaries", "build/hlbvh_clusters.cl", "hlbvh_count_boundaries", Work::Hlbvh,
     true},
    {"hlbvh_scan_counts", "build/hlbvh_clusters.cl", "hlbvh_scan_counts", Work::Hlbvh, false},
    {"hlbvh_write_firsts", "build/hlbvh_clusters.cl", "hlbvh_write_firsts", Work::Hlbvh, true},
    {"hlbvh_init", "build/hlbvh_top.cl", "hlbvh_init", Work::HlbvhLevels, false},
    {"hlbvh_split", "build/hlbvh_top.cl", "hlbvh_split", Work::HlbvhLevels, false},
    {"hlbvh_top_group", "build/hlbvh_top.cl", "hlbvh_top_group", Work::Hlbvh, false},
    {"hlbvh_top_subtrees", "build/hlbvh_top.cl", "hlbvh_top_subtrees", Work::Hlbvh, false},
    {"hlbvh_finish", "build/hlbvh_finish.cl", "hlbvh_finish", Work::Hlbvh, true},
    {"oibvh_build", "build/oibvh.cl", "oibvh_build", Work::Implicit, false},
    {"wide_collapse_open", "build/wide.cl", "wide_collapse_open", Work::WideCompress, false},
    {"wide_collapse_link", "build/wide.cl", "wide_collapse_link", Work::WideCompress, false},
    {"wide_compress", "build/wide.cl", "wide_compress", Work::WideCompress, false},
    {"wide_unpack_words", "build/wide.cl", "wide_unpack_words", Work::WideCompress, false},
    {"wide_refit", "build/wide.cl", "wide_refit", Work::WideCompress, false},
    {"traverse_bk_keys", "build/bk_hash.cl", "traverse_bk_keys", Work::StacklessHash, true},
    {"traverse_bk_scan_reduce", "build/bk_hash.cl", "traverse_bk_scan_reduce", Work::StacklessHash,
     true},
    {"traverse_bk_scan_top", "build/bk_hash.cl", "traverse_bk_scan_top", Work::StacklessHash,
     false},
    {"traverse_bk_tables", "build/bk_hash.cl", "traverse_bk_tables", Work::StacklessHash, true},
    {"traverse_stack_closest", "trace/stack.cl", "traverse_stack_closest", Work::TraceStack, true},
    {"traverse_stack_any", "trace/stack.cl", "traverse_stack_any", Work::OccludedStack, true},
    {"traverse_packet_closest", "trace/packet.cl", "traverse_packet_closest", Work::TracePacket,
     true},
    {"traverse_packet_any", "trace/packet.cl", "traverse_packet_any", Work::OccludedPacket, true},
    {"traverse_stack_implicit_closest", "trace/implicit_stack.cl",
     "traverse_stack_implicit_closest", Work::TraceImplicit, true},
    {"traverse_stack_implicit_any", "trace/implicit_stack.cl", "traverse_stack_implicit_any",
     Work::OccludedImplicit, true},
    {"traverse_bk_closest", "trace/stackless.cl", "traverse_bk_closest", Work::TraceBk, true},
    {"traverse_bk_any", "trace/stackless.cl", "traverse_bk_any", Work::OccludedBk, true},
    {"traverse_wide_closest", "trace/wide.cl", "traverse_wide_closest", Work::TraceWide, true},
    {"traverse_wide_any", "trace/wide.cl", "traverse_wide_any", Work::OccludedWide, true},
};

// The pseudo-key of the width step (BuildOptions::width 0): not a kernel, measured after the
// sweep by tracing the workloads' rays through trees of each width.
constexpr const char* kWidthKey = detail::kWidthTuningKey;

std::vector<std::string> prefixes(const SweepKernel& k) {
  std::vector<std::string> out;
  std::string all = k.timed ? k.timed : k.key;
  std::istringstream in(all);
  for (std::string p; std::getline(in, p, ',');) out.push_back(p);
  return out;
}

std::string wg_label(std::size_t local) {
  return local == detail::kRuntimeLocal ? "null" : std::to_string(local);
}

struct Workloads {
  Context& context;
  const Mesh& mesh;
  Bvh bvh;  // binary (width 2): the stack, packet and stackless kernels
  std::vector<Ray> primary, shadow;
  std::optional<Bvh> implicit;  // built on first use
  std::optional<Bvh> wide;      // width 4, built on first use

  const Bvh& wide_tree() {
    if (!wide) {
      BuildOptions bo;
      bo.width = 4;
      wide = build(context, mesh, bo);
    }
    return *wide;
  }

  const Bvh& implicit_tree() {
    if (!implicit) {
      BuildOptions bo;
      bo.builder = Builder::Implicit;
      implicit = build(context, mesh, bo);
    }
    return *implicit;
  }

  // The query workloads name their kernel exactly: Stack with packets off runs
  // traverse_stack_*, with packets on traverse_packet_* (Auto would pick either by the rays).
  void run(Work w) {
    BuildOptions bo;
    TraceOptions to;
    switch (w) {
      case Work::BuildAuto:
        build(context, mesh, bo);
        return;
      case Work::Apetrei30:
        bo.builder = Builder::Apetrei;
        bo.morton_bits = MortonBits::Bits30;
        build(context, mesh, bo);
        return;
      case Work::Apetrei63:
        bo.builder = Builder::Apetrei;
        bo.morton_bits = MortonBits::Bits63;
        build(context, mesh, bo);
        return;
      case Work::Hlbvh:
        bo.builder = Builder::Hlbvh;
        build(context, mesh, bo);
        return;
      case Work::HlbvhLevels: {
        // One launch per top level (hlbvh_init, hlbvh_split), the GPU shape's path, instead of
        // the two launches a CPU takes for any cluster count (HlbvhLaunch).
        auto& most = context.impl().service<detail::HlbvhLaunch>().top_group_max;
        const std::optional<std::uint32_t> kept = most;
        most = 0;
        bo.builder = Builder::Hlbvh;
        try {
          build(context, mesh, bo);
        } catch (...) {
          most = kept;
          throw;
        }
        most = kept;
        return;
      }
      case Work::StacklessHash:
        bo.builder = Builder::Apetrei;
        bo.morton_bits = MortonBits::Bits30;
        bo.stackless.hash_at_build = true;  // the hash kernels run in build() on every device
        build(context, mesh, bo);
        return;
      case Work::Implicit:
        bo.builder = Builder::Implicit;
        build(context, mesh, bo);
        return;
      case Work::WideCompress: {
        // Every kernel of the wide stage: the collapse, the compression, and a refit of the
        // compressed tree (unpack, refit, compress again).
        bo.width = 8;
        bo.wide.compress = true;
        Bvh compressed = build(context, mesh, bo);
        refit(context, compressed, mesh.vertices);
        return;
      }
      case Work::TraceStack:
      case Work::TracePacket:
        to.traversal = Traversal::Stack;
        to.packets = w == Work::TracePacket ? Packets::On : Packets::Off;
        trace(context, bvh, primary, to);
        return;
      case Work::OccludedStack:
      case Work::OccludedPacket:
        to.traversal = Traversal::Stack;
        to.packets = w == Work::OccludedPacket ? Packets::On : Packets::Off;
        occluded(context, bvh, shadow, to);
        return;
      case Work::TraceImplicit:
        to.traversal = Traversal::Stack;
        trace(context, implicit_tree(), primary, to);
        return;
      case Work::OccludedImplicit:
        to.traversal = Traversal::Stack;
        occluded(context, implicit_tree(), shadow, to);
        return;
      case Work::TraceBk:
        to.traversal = Traversal::Stackless;
        trace(context, bvh, primary, to);
        return;
      case Work::OccludedBk:
        to.traversal = Traversal::Stackless;
        occluded(context, bvh, shadow, to);
        return;
      case Work::TraceWide:
        trace(context, wide_tree(), primary, to);
        return;
      case Work::OccludedWide:
        occluded(context, wide_tree(), shadow, to);
        return;
    }
  }
  std::size_t items(Work w) const {
    if (w == Work::TraceStack || w == Work::TracePacket || w == Work::TraceImplicit ||
        w == Work::TraceBk || w == Work::TraceWide)
      return primary.size();
    if (is_query(w)) return shadow.size();
    return mesh.triangles.size();
  }
};

struct Measured {
  Spread ms;
  std::size_t local = 0;     // the size the launches used
  std::size_t launches = 0;  // per run
  std::string error;         // why it failed, or why it was skipped
  bool skipped = false;      // not run: above what the kernel can run
};

// Times kernel `key` at each of `sizes` (0: the call site's default, first) running workload
// `w`, summing the device time of the kernels matching `names`. Every size first runs once
// untimed (the kernel compiles for it), then the sizes take turns, `reps` rounds, so that the
// load of a shared machine drifts over all of them alike. A size above the least launch limit
// of the kernel variants the default run created (ContextImpl::launch_limit: the kernel's
// work-group limit, and on PoCL its private memory against the worker stack) is skipped with
// the reason, never launched: the library would lower it anyway (ContextImpl::fit_local).
std::vector<Measured> measure(detail::ContextImpl& impl, Workloads& loads, Work w, const char* key,
                              const std::vector<std::string>& names,
                              const std::vector<std::size_t>& sizes, int reps, Progress& progress) {
  std::vector<Measured> out(sizes.size());
  std::vector<std::vector<double>> times(sizes.size());
  auto select = [&](std::size_t size) {
    if (size == 0) {
      impl.erase_local_size(key);
    } else {
      impl.set_local_size(key, size);
    }
  };
  for (int r = -1; r < reps; ++r) {
    for (std::size_t i = 0; i < sizes.size(); ++i) {
      Measured& m = out[i];
      if (!m.error.empty()) continue;
      if (r == -1) {
        progress.step(std::string(key) + " " + (sizes[i] == 0 ? "default" : wg_label(sizes[i])));
        if (i > 0 && sizes[i] != detail::kRuntimeLocal) {
          const detail::ContextImpl::LaunchLimit limit = impl.least_launch_limit(names);
          if (limit.max_local != 0 && sizes[i] > limit.max_local) {
            m.skipped = true;
            m.error = "skipped: above the largest work-group the kernel runs, " +
                      std::to_string(limit.max_local) + " (" + limit.reason + ")";
            continue;
          }
        }
      }
      select(sizes[i]);
      try {
        impl.record_kernel_times(r >= 0);
        loads.run(w);
        if (r < 0) continue;
        double ms = 0;
        std::size_t launches = 0;
        for (const auto& [name, t] : impl.kernel_times()) {
          for (const auto& p : names) {
            if (name.starts_with(p)) {
              ms += t.ms;
              launches += t.launches;
              m.local = t.local;
              break;
            }
          }
        }
        m.launches = launches;
        times[i].push_back(ms);
      } catch (const std::exception& e) {
        impl.record_kernel_times(false);
        m.error = e.what();
      }
      impl.record_kernel_times(false);
      impl.kernel_times();
    }
  }
  impl.erase_local_size(key);
  for (std::size_t i = 0; i < sizes.size(); ++i) out[i].ms = spread_of(times[i]);
  return out;
}

// The width step: builds the tuning mesh at widths 2, 4 and 8 (the builder and traversal at
// their defaults, the tuned work-group sizes in force) and times the camera rays' closest hits
// plus the shadow rays' any hits, the widths taking turns; keeps the fastest in the table where
// it beats the built-in default width as the sizes must (a median 3% lower, the interquartile
// ranges apart). One JSON line per width, one for the choice.
void tune_width(Context& context, Workloads& loads, detail::TuningTable& tuned,
                const std::string& head, int reps) {
  detail::ContextImpl& impl = context.impl();
  impl.clear_local_sizes();
  for (const auto& [key, size] : tuned.sizes) impl.set_local_size(key, size);
  const unsigned widths[] = {2, 4, 8};
  std::vector<Bvh> trees;
  std::vector<std::vector<double>> times(std::size(widths));
  for (const unsigned w : widths) {
    BuildOptions bo;
    bo.width = w;
    trees.push_back(build(context, loads.mesh, bo));
    trace(context, trees.back(), loads.primary);  // warm-up: kernel builds, buffers
    occluded(context, trees.back(), loads.shadow);
  }
  for (int r = 0; r < reps; ++r) {
    for (std::size_t i = 0; i < trees.size(); ++i) {
      const auto start = Clock::now();
      trace(context, trees[i], loads.primary);
      occluded(context, trees[i], loads.shadow);
      times[i].push_back(ms_since(start));
    }
  }
  impl.clear_local_sizes();
  const unsigned built_in = detail::default_width(impl);
  std::size_t best = 0, base = 0;
  std::vector<Spread> spreads;
  for (std::size_t i = 0; i < trees.size(); ++i) {
    spreads.push_back(spread_of(times[i]));
    if (spreads[i].median < spreads[best].median) best = i;
    if (widths[i] == built_in) base = i;
  }
  for (std::size_t i = 0; i < trees.size(); ++i) {
    const Bvh::Stats& s = trees[i].stats();
    std::cout << head << ",\"bench\":\"width_sweep\",\"width\":" << widths[i]
              << ",\"ms\":" << spreads[i].median << ",\"ms_q1\":" << spreads[i].q1
              << ",\"ms_q3\":" << spreads[i].q3
              << ",\"rays\":" << loads.primary.size() + loads.shadow.size()
              << ",\"nodes\":" << s.nodes << ",\"bytes\":" << s.bytes << ",\"sah\":" << s.sah_cost
              << "}" << std::endl;
  }
  const bool keep = best != base && spreads[best].median < 0.97 * spreads[base].median &&
                    spreads[best].q3 < spreads[base].q1;
  if (keep) {
    tuned.sizes[kWidthKey] = widths[best];
  } else {
    tuned.sizes.erase(std::string(kWidthKey));
  }
  std::cout << head << ",\"bench\":\"width_tuned\",\"default_width\":" << widths[base]
            << ",\"best_width\":" << widths[best] << ",\"tuned_width\":"
            << (keep ? std::to_string(widths[best]) : std::string("\"default\"")) << "}"
            << std::endl;
}

Mesh tuning_mesh(const TuneArgs& args, std::string* name) {
  if (!args.scene.empty()) {
    *name = std::filesystem::path(args.scene).stem().string();
    return load_obj(args.scene);
  }
  const std::filesystem::path bunny = std::filesystem::path(args.shared_scenes) / "bunny.obj";
  std::error_code ec;
  if (!args.shared_scenes.empty() && std::filesystem::exists(bunny, ec)) {
    *name = "bunny";
    return load_obj(bunny.string());
  }
  *name = "sphere_81920";
  return scenes::icosphere(6);
}

}  // namespace

std::vector<std::string> sweep_keys() {
  std::vector<std::string> out;
  for (const auto& k : kSweep) out.emplace_back(k.key);
  out.emplace_back(kWidthKey);
  return out;
}

int run_tune(const TuneArgs& args) {
  ContextOptions co;
  co.use_tuning = false;  // measure against the built-in defaults
  Context context(co);
  detail::ContextImpl& impl = context.impl();
  const bool cpu = context.kernel_shape() == KernelShape::Cpu;
  std::string scene;
  const Mesh mesh = tuning_mesh(args, &scene);
  std::cerr << "tune: device " << context.device_name() << ", scene " << scene << " ("
            << mesh.triangles.size() << " triangles)\n";

  BuildOptions binary;
  binary.width = 2;
  Workloads loads{context, mesh, build(context, mesh, binary), {}, {}, {}, {}};
  const int side = args.quick ? 256 : 512;
  const Camera cam = framing_camera(mesh);
  loads.primary = camera_rays(cam, side, side);
  const std::vector<Hit> hits = trace(context, loads.bvh, loads.primary);
  const Aabb box = bounds_of(mesh);
  const float diag = glm::length(box.upper - box.lower);
  const glm::vec3 light =
      0.5f * (box.lower + box.upper) + glm::vec3(0.15f, 0.45f, 0.25f) * (box.upper - box.lower);
  loads.shadow = shadow_rays(mesh, loads.primary, hits, light, 1e-4f * diag).rays;
  const int reps = args.quick ? 5 : 9;

  // The sizes of each kernel: powers of two up to the device's limit (every other power with
  // --quick; those above what the kernel runs are skipped with the reason, see measure), then
  // NULL where allowed.
  struct Plan {
    const SweepKernel* k;
    std::vector<std::size_t> sizes;
  };
  for (const std::string& key : args.only) {
    const auto keys = sweep_keys();
    if (std::find(keys.begin(), keys.end(), key) == keys.end()) {
      std::string all;
      for (const auto& k : keys) all += " " + k;
      throw Error("tune: no kernel '" + key + "' in the sweep; the keys are:" + all);
    }
  }
  std::vector<Plan> plans;
  std::size_t steps = 0;
  for (const SweepKernel& k : kSweep) {
    if (!args.only.empty() &&
        std::find(args.only.begin(), args.only.end(), k.key) == args.only.end())
      continue;
    std::size_t max = impl.limits().max_work_group;
    if (cpu && k.cpu_cap != 0) max = std::min(max, k.cpu_cap);
    if (context.device_type() != DeviceType::Gpu && k.non_gpu_cap != 0) {
      max = std::min(max, k.non_gpu_cap);
    }
    Plan p{&k, {}};
    for (std::size_t s = 1; s <= max; s *= (args.quick ? 4 : 2)) p.sizes.push_back(s);
    if (k.runtime_ok) p.sizes.push_back(detail::kRuntimeLocal);
    steps += p.sizes.size() + 1;
    plans.push_back(std::move(p));
  }

  Progress progress(steps, "tune ");
  detail::TuningTable tuned;
  tuned.device = context.device_name();
  // The file is written after every kernel, so that an interrupted run keeps what it measured
  // (save_tuning replaces it by a rename: never half written).
  const std::string path = !args.write         ? std::string()
                           : !args.out.empty() ? args.out
                                               : detail::default_tuning_path(context.device_name());
  if (args.write && path.empty())
    throw Error("tune: no place for the tuning file (set HOME, XDG_CACHE_HOME or --out)");
  std::size_t done = 0;
  auto save = [&](bool complete) {
    if (!args.write) return;
    const std::time_t now = std::time(nullptr);
    char date[32];
    std::strftime(date, sizeof date, "%Y-%m-%d %H:%M UTC", std::gmtime(&now));
    std::ostringstream comment;
    comment << date << ", scene " << scene << " (" << mesh.triangles.size() << " triangles), "
            << reps << " repeats" << (args.quick ? ", --quick" : "") << "\n";
    if (!complete) comment << "partial: " << done << " of " << plans.size() << " kernels swept\n";
    comment << "sizes kept only where the median beats the default's by more than 3% and the\n"
            << "interquartile ranges of the repeats do not overlap";
    detail::save_tuning(path, detail::format_tuning(tuned, comment.str()));
  };
  const std::string head = "{\"device\":\"" + json_escape(context.device_name()) +
                           "\",\"scene\":\"" + json_escape(scene) +
                           "\",\"triangles\":" + std::to_string(mesh.triangles.size());
  std::vector<Work> works;
  for (const Plan& p : plans) {
    const SweepKernel& k = *p.k;
    const auto names = prefixes(k);
    const std::size_t items = loads.items(k.work);
    const char* unit = is_query(k.work) ? "rays" : "triangles";
    // The default's line names the size its launches used; the others the size asked for (a
    // call site may launch some of its launches at another size, e.g. hlbvh_split's small
    // levels on a CPU).
    auto emit = [&](const Measured& measured, bool is_default, std::size_t asked) {
      Measured m = measured;
      if (!is_default) m.local = asked;
      std::ostringstream line;
      line << head << ",\"bench\":\"wg_sweep\",\"kernel\":\"" << k.key << "\",\"workload\":\""
           << work_name(k.work) << "\",\"wg\":" << (m.local == detail::kRuntimeLocal ? 0 : m.local)
           << ",\"wg_label\":\"" << wg_label(m.local)
           << "\",\"default\":" << (is_default ? "true" : "false") << ",\"launches\":" << m.launches
           << ",\"ms\":" << m.ms.median << ",\"ms_min\":" << m.ms.min << ",\"ms_max\":" << m.ms.max
           << ",\"ms_q1\":" << m.ms.q1 << ",\"ms_q3\":" << m.ms.q3 << ",\"items\":" << items
           << ",\"unit\":\"" << unit << "\",\"mitems_s\":"
           << (m.ms.median > 0 ? static_cast<double>(items) / m.ms.median / 1e3 : 0.0);
      if (!m.error.empty()) line << ",\"error\":\"" << json_escape(m.error) << "\"";
      if (m.skipped) line << ",\"skipped\":true";
      line << "}";
      std::cout << line.str() << std::endl;
    };
    std::vector<std::size_t> sizes{0};
    sizes.insert(sizes.end(), p.sizes.begin(), p.sizes.end());
    const std::vector<Measured> ms =
        measure(impl, loads, k.work, k.key, names, sizes, reps, progress);
    const Measured& base = ms[0];
    emit(base, true, 0);
    if (!base.error.empty()) {
      std::cerr << "\ntune: " << k.key << " failed at its default size in workload "
                << work_name(k.work) << ": " << base.error << "\n";
    }
    Measured best = base;
    std::size_t best_size = 0;  // 0: the default
    std::string skipped;
    for (std::size_t i = 1; i < sizes.size(); ++i) {
      const Measured& m = ms[i];
      emit(m, false, sizes[i]);
      if (m.skipped) {
        skipped += (skipped.empty() ? "" : ", ") + wg_label(sizes[i]);
        if (i + 1 == sizes.size() || !ms[i + 1].skipped) {
          std::cerr << "\ntune: " << k.key << ": skipped " << skipped << ", "
                    << m.error.substr(std::string_view("skipped: ").size()) << "\n";
          skipped.clear();
        }
      } else if (!m.error.empty()) {
        std::cerr << "\ntune: " << k.key << " at " << wg_label(sizes[i]) << " failed: " << m.error
                  << "\n";
      }
      if (m.error.empty() && m.launches > 0 && sizes[i] != base.local &&
          m.ms.median < best.ms.median) {
        best = m;
        best_size = sizes[i];
      }
    }
    // Keep a size only where it beats the default by more than the noise of this machine: a
    // median 3% lower, and the two interquartile ranges apart (its upper quartile below the
    // default's lower one). A size equal to the default's is the same configuration.
    const bool keep = best_size != 0 && best_size != base.local && base.launches > 0 &&
                      best.ms.median < 0.97 * base.ms.median && best.ms.q3 < base.ms.q1;
    if (base.launches == 0) {
      std::cerr << "\ntune: " << k.key << " did not run in workload " << work_name(k.work)
                << "; left at its default\n";
    }
    if (keep) tuned.sizes[k.key] = best_size;
    if (std::find(works.begin(), works.end(), k.work) == works.end()) works.push_back(k.work);
    std::ostringstream line;
    line << head << ",\"bench\":\"wg_tuned\",\"kernel\":\"" << k.key << "\",\"workload\":\""
         << work_name(k.work) << "\",\"default_wg\":\"" << wg_label(base.local)
         << "\",\"default_ms\":" << base.ms.median << ",\"best_wg\":\""
         << wg_label(best_size == 0 ? base.local : best_size) << "\",\"best_ms\":" << best.ms.median
         << ",\"tuned_wg\":\"" << (keep ? wg_label(best_size) : std::string("default"))
         << "\",\"speedup\":"
         << (keep && best.ms.median > 0 ? base.ms.median / best.ms.median : 1.0) << "}";
    std::cout << line.str() << std::endl;
    ++done;
    save(false);
  }
  progress.finish();

  // The whole tuned table against the defaults, per workload, alternating (wall time).
  for (Work w : works) {
    std::vector<double> t_default, t_tuned;
    try {
      for (int r = 0; r < 2 * reps + 1; ++r) {
        for (int tuned_side = 0; tuned_side < 2; ++tuned_side) {
          impl.clear_local_sizes();
          if (tuned_side) {
            for (const auto& [key, size] : tuned.sizes) impl.set_local_size(key, size);
          }
          const auto start = Clock::now();
          loads.run(w);
          impl.finish("tuned workload");
          const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
          if (r > 0) (tuned_side ? t_tuned : t_default).push_back(ms);
        }
      }
    } catch (const std::exception& e) {
      impl.clear_local_sizes();
      std::cerr << "tune: workload " << work_name(w) << " failed in the comparison: " << e.what()
                << "\n";
      continue;
    }
    impl.clear_local_sizes();
    const Spread d = spread_of(t_default), t = spread_of(t_tuned);
    std::cout << head << ",\"bench\":\"tune_total\",\"workload\":\"" << work_name(w)
              << "\",\"items\":" << loads.items(w) << ",\"default_ms\":" << d.median
              << ",\"default_min\":" << d.min << ",\"default_max\":" << d.max
              << ",\"tuned_ms\":" << t.median << ",\"tuned_min\":" << t.min
              << ",\"tuned_max\":" << t.max
              << ",\"speedup\":" << (t.median > 0 ? d.median / t.median : 1.0)
              << ",\"tuned_entries\":" << tuned.sizes.size() << "}" << std::endl;
  }

  if (args.only.empty() ||
      std::find(args.only.begin(), args.only.end(), kWidthKey) != args.only.end()) {
    tune_width(context, loads, tuned, head, reps);
  }

  if (args.write) {
    save(true);
    std::cerr << "tune: wrote " << tuned.sizes.size() << " tuned sizes to " << path << "\n";
  }
  return 0;
}

}  // namespace clbvh::bench
