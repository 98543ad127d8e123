// The option sweep (issue 25): every public option over its edge values (zero, one, odd sizes,
// powers of two up to and past any device's limits, NaN and infinities for the floating ones,
// values outside an enum), for every builder and traversal the option reaches; then the tuned
// work-group size of every kernel over the `clbvh tune --quick` candidates. Each option case
// runs in a child process of its own (this binary again, filtered to
// OptionSweepChild.DISABLED_Run, the case in CLBVH_SWEEP_CASE), so a crash or a hang is that
// case's failure and the sweep goes on; the tuned sizes of one kernel share a child, which
// after a crash starts again past the size that crashed. A case passes when every build
// and query in it answers as the brute-force oracle does, or stops at a clbvh::Error whose
// `option` field is the option swept and whose message names it. Tuned sizes are automatic:
// the library lowers them to what a kernel runs, so there every query must answer.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "host/context_impl.hpp"
#include "lib/build.hpp"
#include "lib/oracle.hpp"
#include "tests/support/rays.hpp"
#include "tests/support/stability.hpp"

namespace clbvh {
namespace {

constexpr const char* kCaseVariable = "CLBVH_SWEEP_CASE";

using Setter = std::function<void(ContextOptions&, BuildOptions&, TraceOptions&)>;

struct Case {
  std::string option;  // "BuildOptions::local_size", the name an Error must give
  std::string value;   // the value, as text
  Setter set;
  bool sets_builder = false;    // the case's own builder, not each of the presets
  bool sets_traversal = false;  // the case's own traversal, not each of the presets
  bool large = false;           // on icosphere(6), 81,920 triangles (the size class that crashed)
};

// ---- The values ------------------------------------------------------------------------------

std::string text_of(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

// Work-group sizes: 0, odd ones, powers of two to 8192 (past PoCL's 4096 and a GPU's 1024;
// every other one below 256, since PoCL compiles each kernel anew for each size), far past,
// and SIZE_MAX (the library's NULL-size sentinel inside).
std::vector<std::size_t> size_values() {
  std::vector<std::size_t> v{0, 3, 100, 1000};
  for (std::size_t p : {1, 2, 4, 16, 64, 256, 512, 1024, 2048, 4096, 8192}) v.push_back(p);
  v.push_back(std::size_t{1} << 30);
  v.push_back(SIZE_MAX);
  return v;
}

std::vector<unsigned> unsigned_values(std::initializer_list<unsigned> interesting) {
  std::vector<unsigned> v{0, 1, 2, 3};
  v.insert(v.end(), interesting);
  v.push_back(UINT_MAX);
  return v;
}

std::vector<double> fraction_values() {
  return {0.0,
          -0.0,
          1e-300,
          0.5,
          1.0,
          std::nextafter(1.0, 2.0),
          -1e-300,
          -1.0,
          2.0,
          std::numeric_limits<double>::quiet_NaN(),
          std::numeric_limits<double>::infinity(),
          -std::numeric_limits<double>::infinity()};
}

template <class Enum>
std::vector<int> enum_values(Enum last) {
  std::vector<int> v;
  for (int i = -1; i <= static_cast<int>(last) + 1; ++i) v.push_back(i);
  v.push_back(INT_MAX);
  return v;
}

// ---- The cases, in a fixed order (parent and child compute the same list) -------------------

std::vector<Case> build_cases() {
  std::vector<Case> out;
  const auto add = [&](const char* field, std::string value, auto apply,
                       bool sets_builder = false) {
    out.push_back({std::string("BuildOptions::") + field, std::move(value),
                   [apply](ContextOptions&, BuildOptions& b, TraceOptions&) { apply(b); },
                   sets_builder});
  };
  for (int v : enum_values(Builder::Implicit)) {
    add(
        "builder", std::to_string(v), [v](BuildOptions& b) { b.builder = static_cast<Builder>(v); },
        true);
  }
  for (int v : enum_values(MortonBits::Bits63)) {
    add("morton_bits", std::to_string(v),
        [v](BuildOptions& b) { b.morton_bits = static_cast<MortonBits>(v); });
  }
  for (double v : fraction_values()) {
    add("duplicate_threshold", text_of(v), [v](BuildOptions& b) { b.duplicate_threshold = v; });
    add("wide_codes_threshold", text_of(v), [v](BuildOptions& b) { b.wide_codes_threshold = v; });
  }
  for (std::uint64_t v : {std::uint64_t{0}, std::uint64_t{1}, std::uint64_t{40}, std::uint64_t{41},
                          std::numeric_limits<std::uint64_t>::max()}) {
    // 40 and 41: either side of Auto's triangles / 8 (320 triangles).
    add("rays_per_build", std::to_string(v), [v](BuildOptions& b) { b.rays_per_build = v; });
  }
  for (unsigned v : unsigned_values({4, 7, 8, 31, 32, 33, 64, 65, 1000})) {
    add("max_leaf_size", std::to_string(v), [v](BuildOptions& b) { b.max_leaf_size = v; });
  }
  for (unsigned v : unsigned_values({4, 16, 63, 64, 65, 128})) {
    add("implicit.leaf_size", std::to_string(v),
        [v](BuildOptions& b) { b.implicit.leaf_size = v; });
  }
  for (bool v : {false, true}) {
    add("implicit.quantize", v ? "true" : "false",
        [v](BuildOptions& b) { b.implicit.quantize = v; });
    add("hlbvh.cluster_sah", v ? "true" : "false",
        [v](BuildOptions& b) { b.hlbvh.cluster_sah = v; });
    add("stackless.hash_at_build", v ? "true" : "false",
        [v](BuildOptions& b) { b.stackless.hash_at_build = v; });
  }
  for (std::size_t v : size_values()) {
    add("local_size", v == SIZE_MAX ? "SIZE_MAX" : std::to_string(v),
        [v](BuildOptions& b) { b.local_size = v; });
  }
  for (unsigned v : unsigned_values({15, 21, 29, 30, 31, 62, 63, 64, 65})) {
    add("hlbvh.cluster_bits", std::to_string(v),
        [v](BuildOptions& b) { b.hlbvh.cluster_bits = v; });
    add("hlbvh.cluster_bits_max", std::to_string(v),
        [v](BuildOptions& b) { b.hlbvh.cluster_bits_max = v; });
  }
  for (unsigned v : unsigned_values({31, 32, 33, 64})) {
    add("hlbvh.top_bins", std::to_string(v), [v](BuildOptions& b) { b.hlbvh.top_bins = v; });
  }
  return out;
}

std::vector<Case> trace_cases() {
  std::vector<Case> out;
  const auto add = [&](const char* field, std::string value, auto apply,
                       bool sets_traversal = false) {
    out.push_back({std::string("TraceOptions::") + field, std::move(value),
                   [apply](ContextOptions&, BuildOptions&, TraceOptions& t) { apply(t); }, false,
                   sets_traversal});
  };
  for (int v : enum_values(Traversal::Stackless)) {
    add(
        "traversal", std::to_string(v),
        [v](TraceOptions& t) { t.traversal = static_cast<Traversal>(v); }, true);
  }
  for (int v : enum_values(Packets::On)) {
    add("packets", std::to_string(v),
        [v](TraceOptions& t) { t.packets = static_cast<Packets>(v); });
  }
  for (unsigned v : unsigned_values({4, 5, 8})) {
    add("stack_width", std::to_string(v), [v](TraceOptions& t) { t.stack_width = v; });
  }
  for (std::size_t v : size_values()) {
    add("local_size", v == SIZE_MAX ? "SIZE_MAX" : std::to_string(v),
        [v](TraceOptions& t) { t.local_size = v; });
  }
  // counters: the statistics variant (the child passes a vector where this case asks).
  add("counters", "a vector", [](TraceOptions&) {});
  return out;
}

std::vector<Case> context_cases() {
  std::vector<Case> out;
  const auto add = [&](const char* field, std::string value, auto apply) {
    out.push_back({std::string("ContextOptions::") + field, std::move(value),
                   [apply](ContextOptions& c, BuildOptions&, TraceOptions&) { apply(c); }});
  };
  for (const char* v : {"", "cpu", "gpu", "no such device", "\x01\xff"}) {
    add("device", v, [v = std::string(v)](ContextOptions& c) { c.device = v; });
  }
  for (const char* v :
       {"", "-DCLBVH_UNUSED=1", "-Dload_vertex=(", "-cl-no-such-option", "-I", "-w -D", "-I -DX"}) {
    add("build_options", v, [v = std::string(v)](ContextOptions& c) { c.build_options = v; });
  }
  for (std::size_t v :
       {std::size_t{0}, std::size_t{1}, std::size_t{4096}, std::size_t{1} << 20, SIZE_MAX}) {
    add("max_alloc_bytes", std::to_string(v), [v](ContextOptions& c) { c.max_alloc_bytes = v; });
    add("buffer_pool_bytes", std::to_string(v),
        [v](ContextOptions& c) { c.buffer_pool_bytes = v; });
  }
  for (const char* v : {"/nonexistent/dir/x.tune", "/", "/dev/null", "/proc/self/status"}) {
    add("tuning_file", v, [v = std::string(v)](ContextOptions& c) { c.tuning_file = v; });
  }
  for (int v : enum_values(KernelShape::Gpu)) {
    add("kernel_shape", std::to_string(v),
        [v](ContextOptions& c) { c.kernel_shape = static_cast<KernelShape>(v); });
  }
  return out;
}

// The size class that crashed before issue 25: oibvh_build's work-items keep several arrays
// of 64 boxes in private memory, and on PoCL a group of 1000 or more overran the worker stack
// on 81,920 triangles and more.
std::vector<Case> large_cases() {
  std::vector<Case> out;
  for (std::size_t v : {std::size_t{512}, std::size_t{1000}, std::size_t{1024}, std::size_t{2048},
                        std::size_t{4096}}) {
    out.push_back({"BuildOptions::local_size", std::to_string(v),
                   [v](ContextOptions&, BuildOptions& b, TraceOptions&) {
                     b.builder = Builder::Implicit;
                     b.local_size = v;
                   },
                   true, false, true});
  }
  return out;
}

// The tuned kernels (the keys of kSweep in benchmarks/tune_bench.cpp) with the prefixes of the
// kernel names they time and the builder or traversal whose run launches them.
struct TunedKernel {
  const char* key;
  const char* prefixes;  // ','-separated
  const char* workload;  // a builder preset, or "trace:<traversal preset>"
  bool large = false;    // on icosphere(6): the CPU radix sort sorts fewer than 2^15 keys in
                         // one work-item (radix_sort_cpu_small), without these kernels
};

const TunedKernel kTuned[] = {
    {"morton_bounds_partial", "morton_bounds_partial", "apetrei30"},
    {"morton_bounds_final", "morton_bounds_final", "apetrei30"},
    {"morton_codes30", "morton_codes30", "apetrei30"},
    {"morton_codes63", "morton_codes63", "apetrei63"},
    {"morton_count_duplicates", "morton_count_duplicates", "auto"},
    {"radix_sort_pass",
     "radix_sort_cpu_count,radix_sort_cpu_scatter,radix_sort_cpu_buckets,radix_sort_gpu_count,"
     "radix_sort_gpu_scatter",
     "apetrei30", true},
    {"radix_sort_scan", "radix_sort_scan", "apetrei30", true},
    {"morton_gather_triangles", "morton_gather_triangles", "apetrei30"},
    {"apetrei_build", "apetrei_build", "apetrei30"},
    {"hlbvh_count_boundaries", "hlbvh_count_boundaries", "hlbvh"},
    {"hlbvh_scan_counts", "hlbvh_scan_counts", "hlbvh"},
    {"hlbvh_write_firsts", "hlbvh_write_firsts", "hlbvh"},
    {"hlbvh_init", "hlbvh_init", "hlbvh_levels"},
    {"hlbvh_split", "hlbvh_split", "hlbvh_levels"},
    {"hlbvh_top_group", "hlbvh_top_group", "hlbvh"},
    {"hlbvh_top_subtrees", "hlbvh_top_subtrees", "hlbvh"},
    {"hlbvh_finish", "hlbvh_finish", "hlbvh"},
    {"oibvh_build", "oibvh_build", "implicit"},
    {"oibvh_frame_records", "oibvh_frame_records", "implicit_q"},
    {"oibvh_quantize", "oibvh_quantize", "implicit_q"},
    {"traverse_bk_keys", "traverse_bk_keys", "stackless_hash"},
    {"traverse_bk_scan_reduce", "traverse_bk_scan_reduce", "stackless_hash"},
    {"traverse_bk_scan_top", "traverse_bk_scan_top", "stackless_hash"},
    {"traverse_bk_tables", "traverse_bk_tables", "stackless_hash"},
    {"traverse_stack_closest", "traverse_stack_closest", "trace:stack"},
    {"traverse_stack_any", "traverse_stack_any", "trace:stack"},
    {"traverse_packet_closest", "traverse_packet_closest", "trace:packets"},
    {"traverse_packet_any", "traverse_packet_any", "trace:packets"},
    {"traverse_stack_implicit_closest", "traverse_stack_implicit_closest", "trace:implicit"},
    {"traverse_stack_implicit_any", "traverse_stack_implicit_any", "trace:implicit"},
    {"traverse_bk_closest", "traverse_bk_closest", "trace:stackless"},
    {"traverse_bk_any", "traverse_bk_any", "trace:stackless"},
};

// The `clbvh tune --quick` candidates, an odd size, and NULL.
const std::size_t kTunedSizes[] = {1, 3, 4, 16, 64, 256, 1024, 4096, detail::kRuntimeLocal};

// ---- The child: one case ---------------------------------------------------------------------

struct Preset {
  const char* name;
  std::function<void(BuildOptions&)> apply;
};

// The builder presets (by name, or "every") a case of `option` runs under.
std::string builders_of(const std::string& option) {
  const std::string field = option.substr(option.find("::") + 2);
  if (option.starts_with("TraceOptions::")) return "apetrei30 implicit";
  if (option.starts_with("ContextOptions::")) return "apetrei30 hlbvh implicit";
  if (field.starts_with("hlbvh.")) return "hlbvh cluster_sah auto";
  if (field.starts_with("implicit.")) return "implicit implicit_q auto";
  if (field == "max_leaf_size") return "apetrei30 apetrei63 hlbvh cluster_sah";
  if (field == "duplicate_threshold" || field == "wide_codes_threshold" ||
      field == "rays_per_build")
    return "apetrei30 hlbvh auto";  // Auto reads them; the others must ignore them
  return "every";  // morton_bits, local_size, stackless.hash_at_build, the large cases
}

const std::vector<Preset>& builder_presets() {
  static const std::vector<Preset> presets = {
      {"apetrei30",
       [](BuildOptions& b) {
         b.builder = Builder::Apetrei;
         b.morton_bits = MortonBits::Bits30;
       }},
      {"apetrei63",
       [](BuildOptions& b) {
         b.builder = Builder::Apetrei;
         b.morton_bits = MortonBits::Bits63;
       }},
      {"hlbvh", [](BuildOptions& b) { b.builder = Builder::Hlbvh; }},
      {"cluster_sah",
       [](BuildOptions& b) {
         b.builder = Builder::Hlbvh;
         b.hlbvh.cluster_sah = true;
       }},
      {"implicit", [](BuildOptions& b) { b.builder = Builder::Implicit; }},
      {"implicit_q",
       [](BuildOptions& b) {
         b.builder = Builder::Implicit;
         b.implicit.quantize = true;
       }},
      {"auto", [](BuildOptions&) {}},
  };
  return presets;
}

const test::TraversalChoice* traversal_preset(const std::string& name) {
  for (const auto& t : test::kStabilityTraversals) {
    if (name == t.name) return &t;
  }
  return nullptr;
}

// On the large mesh fewer rays, so that the oracle stays quick: camera rays, random rays and
// rays aimed at triangles.
std::vector<Ray> large_rays(const Mesh& mesh) {
  test::RayMaker rm(251);
  const Aabb box = test::bounds_of(mesh);
  std::vector<Ray> rays;
  test::add_camera_rays(rays, {0.5f, 0.5f, 3.0f}, 0.5f * (box.lower + box.upper), 16, 12, 0.8f);
  test::add_random_rays(rays, rm, box, 32);
  test::add_aimed_rays(rays, rm, mesh, box, 64);
  return rays;
}

class Child {
 public:
  explicit Child(bool large)
      : mesh_(large ? scenes::icosphere(6) : scenes::icosphere(2)),
        rays_(large ? large_rays(mesh_) : test::mixed_rays(mesh_, {0.5f, 0.5f, 3.0f}, 252, 100)),
        expected_(ref::trace_brute(mesh_, rays_)) {}

  // Runs `c` over every builder and traversal preset it applies to; false when anything
  // answered wrong or failed otherwise than with an Error naming c.option.
  bool run(const Case& c) {
    ContextOptions co;
    BuildOptions ignored_b;
    TraceOptions ignored_t;
    c.set(co, ignored_b, ignored_t);
    std::optional<Context> ctx;
    if (!attempt(c, "Context", [&] { ctx.emplace(co); })) return ok_;
    // Where each option acts, so that the sweep stays within a CI budget (about 300 children):
    // a build option under the builders it reaches (and Auto) with the Stack and Stackless
    // kernels; a trace option under every traversal over an explicit and an implicit tree
    // (the traversal kernels differ between those only); a context option under three builders
    // and two traversals. `every` overrides for options that reach every builder.
    const std::string builders = builders_of(c.option);
    const bool trace_case = c.option.starts_with("TraceOptions::");
    std::vector<const Preset*> presets;
    for (const Preset& p : builder_presets()) {
      if (builders == "every" ||
          (" " + builders + " ").find(std::string(" ") + p.name + " ") != std::string::npos) {
        presets.push_back(&p);
      }
    }
    if (c.sets_builder) presets = {nullptr};
    for (const Preset* p : presets) {
      BuildOptions bo;
      TraceOptions to;
      ContextOptions unused;
      if (p != nullptr) p->apply(bo);
      c.set(unused, bo, to);
      const std::string where = p == nullptr ? std::string("build") : std::string(p->name);
      std::optional<Bvh> bvh;
      if (!attempt(c, where + " build", [&] { bvh.emplace(build(*ctx, mesh_, bo)); })) continue;
      for (const auto& t : test::kStabilityTraversals) {
        if (c.sets_traversal && &t != &test::kStabilityTraversals[0]) break;
        if (!trace_case && std::string(t.name) != "stack" && std::string(t.name) != "stackless")
          continue;
        TraceOptions query;
        if (!c.sets_traversal) t.apply(query);
        c.set(unused, bo, query);
        std::vector<TraversalCounters> counters;
        if (c.option == "TraceOptions::counters") query.counters = &counters;
        const std::string at = where + " / " + (c.sets_traversal ? "trace" : t.name);
        check_queries(c, *ctx, *bvh, query, at);
        if (query.counters && ok_ && counters.size() != rays_.size()) {
          fail(at + ": " + std::to_string(counters.size()) + " counters for " +
               std::to_string(rays_.size()) + " rays");
        }
      }
    }
    return ok_;
  }

  // Tuned work-group size `size` of kernel `k`: the workload that launches it must answer as
  // the oracle does (the library lowers a tuned size to what the kernel runs), and must have
  // launched one of its kernels.
  // Runs the sizes of kTunedSizes from index `first` on, one after another in one Context,
  // announcing each on stderr ("SWEEP SIZE i") so that the parent knows which one a crash hit.
  bool run_tuned_from(const TunedKernel& k, std::size_t first) {
    ContextOptions co;
    co.use_tuning = false;
    Context ctx(co);
    for (std::size_t i = first; i < std::size(kTunedSizes); ++i) {
      std::fprintf(stderr, "SWEEP SIZE %zu\n", i);
      run_tuned(ctx, k, kTunedSizes[i]);
    }
    return ok_;
  }

  void run_tuned(Context& ctx, const TunedKernel& k, std::size_t size) {
    detail::ContextImpl& impl = ctx.impl();
    impl.clear_local_sizes();
    impl.service<detail::HlbvhLaunch>().top_group_max.reset();
    impl.set_local_size(k.key, size);
    impl.record_kernel_times(true);
    const std::string workload = k.workload;
    const std::string label =
        std::string(k.key) + " " + (size == detail::kRuntimeLocal ? "null" : std::to_string(size));
    try {
      BuildOptions bo;
      std::string traversal = "stack";
      if (workload.starts_with("trace:")) {
        traversal = workload.substr(6);
        if (traversal == "implicit") {
          bo.builder = Builder::Implicit;
          traversal = "stack";
        } else {
          bo.builder = Builder::Apetrei;
          bo.width = 2;  // the binary tree's kernels (a wide tree runs trace/wide.cl)
        }
      } else if (workload == "hlbvh_levels") {
        impl.service<detail::HlbvhLaunch>().top_group_max = 0;  // one launch per top level
        bo.builder = Builder::Hlbvh;
      } else if (workload == "stackless_hash") {
        bo.builder = Builder::Apetrei;
        bo.width = 2;  // only binary trees have the hash
        bo.stackless.hash_at_build = true;
      } else {
        for (const Preset& p : builder_presets()) {
          if (workload == p.name) p.apply(bo);
        }
      }
      const Bvh bvh = build(ctx, mesh_, bo);
      TraceOptions to;
      traversal_preset(traversal)->apply(to);
      check_queries_or_fail(ctx, bvh, to, label);
    } catch (const std::exception& e) {
      fail(label + ": " + e.what());
    }
    bool ran = false;
    std::istringstream names(k.prefixes);
    const auto times = impl.kernel_times();
    for (std::string p; std::getline(names, p, ',');) {
      for (const auto& [name, t] : times) ran = ran || (name.starts_with(p) && t.launches > 0);
    }
    if (!ran) fail(label + ": no kernel " + k.prefixes + " ran in workload " + workload);
    impl.record_kernel_times(false);
  }

 private:
  void fail(const std::string& what) {
    std::fprintf(stderr, "SWEEP WRONG: %s\n", what.c_str());
    ok_ = false;
  }

  // Runs f; true when it returned. An Error must name the option (field and message).
  bool attempt(const Case& c, const std::string& where, const std::function<void()>& f) {
    std::fprintf(stderr, "sweep: %s = %s: %s\n", c.option.c_str(), c.value.c_str(), where.c_str());
    try {
      f();
      return true;
    } catch (const Error& e) {
      const std::string msg = e.what();
      std::fprintf(stderr, "sweep:   Error (option '%s', value '%s', limit '%s'): %s\n",
                   e.option.c_str(), e.value.c_str(), e.limit.c_str(), msg.substr(0, 300).c_str());
      if (e.option != c.option) fail(where + ": the Error's option is '" + e.option + "'");
      if (msg.find(c.option) == std::string::npos) fail(where + ": the message does not name it");
    } catch (const std::exception& e) {
      fail(where + ": not a clbvh::Error: " + e.what());
    }
    return false;
  }

  void check_queries(const Case& c, Context& ctx, const Bvh& bvh, const TraceOptions& to,
                     const std::string& at) {
    std::vector<Hit> hits;
    std::vector<std::uint8_t> any;
    if (!attempt(c, at + " trace", [&] { hits = trace(ctx, bvh, rays_, to); })) return;
    if (!attempt(c, at + " occluded", [&] { any = occluded(ctx, bvh, rays_, to); })) return;
    compare(hits, any, at);
  }

  void check_queries_or_fail(Context& ctx, const Bvh& bvh, const TraceOptions& to,
                             const std::string& at) {
    compare(trace(ctx, bvh, rays_, to), occluded(ctx, bvh, rays_, to), at);
  }

  void compare(const std::vector<Hit>& hits, const std::vector<std::uint8_t>& any,
               const std::string& at) {
    for (std::size_t i = 0; i < rays_.size(); ++i) {
      const bool closest_ok = test::same_hit(hits[i], expected_[i]);
      const bool any_ok = any[i] == (expected_[i].prim != kMiss ? 1 : 0);
      if (!closest_ok || !any_ok) {
        fail(at + ": ray " + std::to_string(i) + " " + test::describe(rays_[i]) + " got " +
             test::describe(hits[i]) + " occluded " + std::to_string(any[i]) + ", expected " +
             test::describe(expected_[i]));
        return;
      }
    }
  }

  Mesh mesh_;
  std::vector<Ray> rays_;
  std::vector<Hit> expected_;
  bool ok_ = true;
};

std::vector<Case> cases_of(const std::string& family) {
  if (family == "build") return build_cases();
  if (family == "trace") return trace_cases();
  if (family == "context") return context_cases();
  if (family == "large") return large_cases();
  return {};
}

// The child's entry: CLBVH_SWEEP_CASE is "<family>:<index>" or "tuned:<key index>:<size index>".
// Exit status 0: the case passed; 1: it answered wrong (the reasons on stderr).
TEST(OptionSweepChild, DISABLED_Run) {
  const char* spec = std::getenv(kCaseVariable);
  if (spec == nullptr) GTEST_SKIP() << "run by the OptionSweep tests, with " << kCaseVariable;
  std::string family(spec);
  const std::size_t colon = family.find(':');
  ASSERT_NE(colon, std::string::npos) << spec;
  const std::string rest = family.substr(colon + 1);
  family.resize(colon);
  bool ok = false;
  if (family == "crash") std::raise(SIGSEGV);  // OptionSweepHarness
  if (family == "tuned") {
    const std::size_t second = rest.find(':');
    const TunedKernel& k = kTuned[std::stoul(rest.substr(0, second))];
    ok = Child(k.large).run_tuned_from(k, std::stoul(rest.substr(second + 1)));
  } else {
    const std::vector<Case> cases = cases_of(family);
    const Case& c = cases.at(std::stoul(rest));
    ok = Child(c.large).run(c);
  }
  // The parent takes exit status 0 only with this line: a child that ran no case (a filter
  // that matched nothing) exits 0 too.
  std::fprintf(stderr, "SWEEP DONE\n");
  std::fflush(stderr);
  std::_Exit(ok ? 0 : 1);
}

// ---- The parent ------------------------------------------------------------------------------

struct Outcome {
  bool exited = false;
  int code = -1;  // exit status, when exited
  int signal = 0;
  bool timed_out = false;
  double seconds = 0;
  std::string output;
};

// Runs this binary's OptionSweepChild.DISABLED_Run with `spec`, collecting its stderr and
// stdout; a child that runs past `timeout_s` is killed (SIGKILL) and reported as a hang.
Outcome run_child(const std::string& spec, double timeout_s) {
  const auto start = std::chrono::steady_clock::now();
  Outcome out;
  int pipe_fd[2];
  if (pipe(pipe_fd) != 0) {
    out.output = std::string("pipe: ") + std::strerror(errno);
    return out;
  }
  // Everything the child needs, made before fork: between fork and exec only async-signal-safe
  // calls are allowed (this process may have OpenCL threads).
  const std::string variable = std::string(kCaseVariable) + "=" + spec;
  std::vector<std::string> env_text{variable};
  for (char** e = environ; *e != nullptr; ++e) {
    if (std::strncmp(*e, kCaseVariable, std::strlen(kCaseVariable)) != 0) env_text.emplace_back(*e);
  }
  std::vector<char*> envp;
  for (std::string& s : env_text) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::string self = "/proc/self/exe", filter = "--gtest_filter=OptionSweepChild.DISABLED_Run",
              disabled = "--gtest_also_run_disabled_tests", brief = "--gtest_brief=1";
  char* argv[] = {self.data(), filter.data(), disabled.data(), brief.data(), nullptr};
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(pipe_fd[1], STDOUT_FILENO);
    dup2(pipe_fd[1], STDERR_FILENO);
    close(pipe_fd[0]);
    close(pipe_fd[1]);
    execve("/proc/self/exe", argv, envp.data());
    _exit(127);
  }
  close(pipe_fd[1]);
  if (pid < 0) {
    close(pipe_fd[0]);
    out.output = std::string("fork: ") + std::strerror(errno);
    return out;
  }
  char buffer[4096];
  for (;;) {
    const double left =
        timeout_s - std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (left <= 0) {
      out.timed_out = true;
      kill(pid, SIGKILL);
      break;
    }
    pollfd p{pipe_fd[0], POLLIN, 0};
    const int ready = poll(&p, 1, static_cast<int>(left * 1000) + 1);
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) continue;
    const ssize_t n = read(pipe_fd[0], buffer, sizeof buffer);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    out.output.append(buffer, static_cast<std::size_t>(n));
  }
  close(pipe_fd[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  out.exited = WIFEXITED(status);
  if (out.exited) out.code = WEXITSTATUS(status);
  if (WIFSIGNALED(status)) out.signal = WTERMSIG(status);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

// The last `bytes` of `text`, for a failure message.
std::string tail(const std::string& text, std::size_t bytes = 3000) {
  return text.size() <= bytes ? text : "..." + text.substr(text.size() - bytes);
}

void expect_passes(const std::string& spec, const std::string& what) {
  const Outcome o = run_child(spec, 120.0);
  if (o.timed_out) {
    ADD_FAILURE() << what << ": hung (killed after " << o.seconds << " s)\n" << tail(o.output);
  } else if (o.signal != 0) {
    ADD_FAILURE() << what << ": crashed with signal " << o.signal << " (" << strsignal(o.signal)
                  << ")\n"
                  << tail(o.output);
  } else if (!o.exited || o.code != 0) {
    ADD_FAILURE() << what << ": exit status " << o.code << "\n" << tail(o.output);
  } else if (o.output.find("SWEEP DONE") == std::string::npos) {
    ADD_FAILURE() << what << ": the child ran no case\n" << tail(o.output);
  }
}

// Under AddressSanitizer (scripts/sanitize.sh runs the whole suite again, every child several
// times slower) every third value of each option: the sanitizer still sees each option's code
// paths, and the plain run covers every value.
#if defined(__SANITIZE_ADDRESS__)
constexpr std::size_t kStride = 3;
#else
constexpr std::size_t kStride = 1;
#endif

// One ctest test per option (gtest_discover_tests lists each instance), so ctest -j spreads
// the sweep and a failure names the option.
class OptionSweep : public testing::TestWithParam<std::string> {};

// The test name of an option: "BuildOptions::hlbvh.top_bins" -> "BuildOptions_hlbvh_top_bins".
std::string param_name(const std::string& option) {
  std::string name = option;
  name.replace(name.find("::"), 2, "_");
  std::replace(name.begin(), name.end(), '.', '_');
  return name;
}

TEST_P(OptionSweep, WorksOrRaisesAnErrorNamingTheOption) {
  const std::string option = GetParam();
  std::size_t ran = 0;
  for (const char* family : {"build", "trace", "context", "large"}) {
    const std::vector<Case> cases = cases_of(family);
    for (std::size_t i = 0; i < cases.size(); ++i) {
      if (param_name(cases[i].option) != option && !(option == "large" && cases[i].large)) {
        continue;
      }
      if (option != "large" && cases[i].large) continue;
      if (ran++ % kStride != 0) continue;
      expect_passes(std::string(family) + ":" + std::to_string(i),
                    cases[i].option + " = " + cases[i].value);
    }
  }
  EXPECT_GT(ran, 0u) << "no case for " << option;
}

std::vector<std::string> option_names() {
  std::vector<std::string> out;
  for (const char* family : {"build", "trace", "context"}) {
    for (const Case& c : cases_of(family)) {
      const std::string name = param_name(c.option);
      if (std::find(out.begin(), out.end(), name) == out.end()) out.push_back(name);
    }
  }
  out.emplace_back("large");
  return out;
}

INSTANTIATE_TEST_SUITE_P(Options, OptionSweep, testing::ValuesIn(option_names()),
                         [](const testing::TestParamInfo<std::string>& p) { return p.param; });

// The tuned work-group size of every kernel over the tune candidates (item 5 of issue 25).
class TunedSizeSweep : public testing::TestWithParam<std::size_t> {};

// One child runs the sizes of a kernel in turn (a Context each would double the sweep's
// time); where one crashes or hangs, that size fails and a new child goes on from the next.
TEST_P(TunedSizeSweep, EveryCandidateRunsAndAnswersAsTheOracle) {
  const TunedKernel& k = kTuned[GetParam()];
  const auto label = [&](std::size_t i) {
    return std::string(k.key) + " tuned to " +
           (kTunedSizes[i] == detail::kRuntimeLocal ? std::string("null")
                                                    : std::to_string(kTunedSizes[i]));
  };
  for (std::size_t first = 0; first < std::size(kTunedSizes);) {
    const Outcome o =
        run_child("tuned:" + std::to_string(GetParam()) + ":" + std::to_string(first), 180.0);
    if (o.exited && o.code == 0) {
      EXPECT_NE(o.output.find("SWEEP DONE"), std::string::npos)
          << k.key << ": the child ran no case\n"
          << tail(o.output);
      break;
    }
    if (o.exited) {
      ADD_FAILURE() << k.key << ": exit status " << o.code << "\n" << tail(o.output);
      break;
    }
    // The size the child had started last.
    std::size_t at = first;
    for (std::size_t pos = o.output.find("SWEEP SIZE "); pos != std::string::npos;
         pos = o.output.find("SWEEP SIZE ", pos + 1)) {
      at = std::stoul(o.output.substr(pos + 11));
    }
    ADD_FAILURE() << label(at) << ": "
                  << (o.timed_out ? "hung" : "crashed with signal " + std::to_string(o.signal))
                  << "\n"
                  << tail(o.output);
    first = at + 1;
  }
}

INSTANTIATE_TEST_SUITE_P(Kernels, TunedSizeSweep, testing::Range<std::size_t>(0, std::size(kTuned)),
                         [](const testing::TestParamInfo<std::size_t>& p) {
                           return std::string(kTuned[p.param].key);
                         });

// The harness itself: a child that crashes is a crash, not a pass (the sweep cannot pass by
// losing its children).
TEST(OptionSweepHarness, ACrashingChildIsReportedAsACrash) {
  const Outcome crash = run_child("crash:0", 60.0);
  EXPECT_FALSE(crash.timed_out) << crash.output;
  EXPECT_FALSE(crash.exited) << crash.output;
  // SIGSEGV; under AddressSanitizer (abort_on_error=1) its handler turns it into SIGABRT.
  EXPECT_TRUE(crash.signal == SIGSEGV || crash.signal == SIGABRT)
      << "signal " << crash.signal << "\n"
      << crash.output;
  const Outcome good = run_child("tuned:0:0", 60.0);
  EXPECT_TRUE(good.exited && good.code == 0) << good.output;
  EXPECT_NE(good.output.find("SWEEP DONE"), std::string::npos) << good.output;
  // A filter that matches no case: exit status 0 but no verdict, which the sweep fails.
  const Outcome none = run_child("no_such_family:0", 60.0);
  EXPECT_EQ(none.output.find("SWEEP DONE"), std::string::npos) << none.output;
}

}  // namespace
}  // namespace clbvh
