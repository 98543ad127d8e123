// `clbvh bench --stability`: the stability suite's cases (tests/support/stability.hpp) as
// tables of what each builder x traversal reaches, how fast it traces, whether every answer is
// the oracle's, and what the library did; then refit against rebuild after deformations.
#include "benchmarks/stability_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include "benchmarks/measure.hpp"
#include "clbvh/clbvh.hpp"
#include "lib/oracle.hpp"
#include "tests/support/stability.hpp"

namespace clbvh::bench {
namespace {

const char* builder_name(Builder b) {
  switch (b) {
    case Builder::Apetrei:
      return "apetrei";
    case Builder::Hlbvh:
      return "hlbvh";
    case Builder::Implicit:
      return "implicit";
    default:
      return "auto";
  }
}

bool wanted(const std::string& name, const std::vector<std::string>& filters) {
  if (filters.empty()) return true;
  for (const std::string& f : filters) {
    if (name.find(f) != std::string::npos) return true;
  }
  return false;
}

// The case tables. Returns the total mismatch count.
std::size_t case_tables(Context& ctx, const std::vector<std::string>& filters, int repeats) {
  std::size_t total = 0;
  for (const std::string& name : test::stability_case_names()) {
    if (!wanted(name, filters)) continue;
    std::cerr << "stability: " << name << "\n";
    const test::StabilityCase c = test::stability_case(name);
    const std::vector<Hit> expected = ref::trace_brute(c.mesh, c.rays);
    std::size_t hits = 0;
    for (const Hit& h : expected) hits += h.prim != kMiss;
    std::printf("\n### %s\n\n%zu triangles, %zu rays (%zu hit)%s\n\n", name.c_str(),
                c.mesh.triangles.size(), c.rays.size(), hits,
                c.closed ? "; every ray starts inside a closed mesh" : "");
    std::printf(
        "| builder | traversal | depth | SAH | MRays/s | mismatches | what the library did |\n");
    std::printf("| --- | --- | ---: | ---: | ---: | ---: | --- |\n");
    for (const test::BuilderChoice& b : test::kStabilityBuilders) {
      for (const test::TraversalChoice& t : test::kStabilityTraversals) {
        const test::StabilityRun run = test::run_against_oracle(ctx, c, expected, b, t, repeats);
        const std::size_t wrong = run.closest_mismatches + run.any_mismatches + run.leaks;
        total += wrong;
        const double mrays =
            run.trace_ms > 0 ? static_cast<double>(c.rays.size()) / run.trace_ms / 1e3 : 0.0;
        std::string did = run.did;
        if (b.builder == Builder::Auto) {
          // Stats::builder says what Auto chose; library_actions already names it.
        } else if (run.stats.builder != b.builder) {
          did += std::string("; ran ") + builder_name(run.stats.builder);
        }
        if (c.closed) did += "; leaks " + std::to_string(run.leaks);
        std::printf("| %s | %s | %zu | %.2f | %.2f | %zu | %s |\n", b.name, t.name, run.stats.depth,
                    run.stats.sah_cost, mrays, wrong, did.c_str());
        std::fflush(stdout);
      }
    }
  }
  return total;
}

// The refit table. Returns the total mismatch count.
std::size_t refit_table(Context& ctx, int repeats) {
  std::size_t total = 0;
  std::printf("\n### refit after deformation (Traversal::Stackless)\n\n");
  std::printf(
      "| deformation | builder | SAH refit | SAH rebuilt | ratio | refit ms | build ms | "
      "MRays/s refit | MRays/s rebuilt | rebuild pays off after | mismatches |\n");
  std::printf("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
  for (const test::Deformation& d : test::refit_deformations()) {
    std::cerr << "stability: refit " << d.name << "\n";
    std::vector<Ray> rays;
    test::RayMaker rm(240);
    const Aabb box = test::bounds_of(d.moved);
    test::add_camera_rays(rays, {0.5f, 1.5f, 4.0f}, 0.5f * (box.lower + box.upper), 160, 100, 0.8f);
    test::add_random_rays(rays, rm, box, 16000);
    test::add_aimed_rays(rays, rm, d.moved, box, 16000);
    const std::vector<Hit> expected = ref::trace_brute(d.moved, rays);
    for (const test::BuilderChoice& b : test::kStabilityBuilders) {
      BuildOptions options;
      options.builder = b.builder;
      Bvh refitted = build(ctx, d.original, options);
      std::vector<double> refit_ms, build_ms, trace_refit, trace_fresh;
      for (int r = 0; r < repeats; ++r) {
        const auto start = Clock::now();
        refit(ctx, refitted, d.moved.vertices);
        refit_ms.push_back(ms_since(start));
      }
      Bvh fresh;
      for (int r = 0; r < repeats; ++r) {
        fresh = build(ctx, d.moved, options);
        build_ms.push_back(fresh.stats().build_ms);
      }
      std::vector<Hit> got_refit, got_fresh;
      for (int r = 0; r < repeats; ++r) {  // alternating, so both see the same machine load
        auto start = Clock::now();
        got_refit = trace(ctx, refitted, rays);
        trace_refit.push_back(ms_since(start));
        start = Clock::now();
        got_fresh = trace(ctx, fresh, rays);
        trace_fresh.push_back(ms_since(start));
      }
      std::size_t wrong = 0;
      for (std::size_t i = 0; i < rays.size(); ++i) {
        wrong += !test::same_hit(got_refit[i], expected[i]);
        wrong += !test::same_hit(got_fresh[i], expected[i]);
      }
      total += wrong;
      const double n = static_cast<double>(rays.size());
      const double per_ray_gain = (median(trace_refit) - median(trace_fresh)) / n;  // ms per ray
      const double extra_build = median(build_ms) - median(refit_ms);
      char payoff[64];
      if (per_ray_gain <= 0) {
        std::snprintf(payoff, sizeof payoff, "never (refit traces as fast)");
      } else {
        std::snprintf(payoff, sizeof payoff, "%.3g rays",
                      std::max(0.0, extra_build) / per_ray_gain);
      }
      std::printf("| %s | %s | %.2f | %.2f | %.3f | %.2f | %.2f | %.2f | %.2f | %s | %zu |\n",
                  d.name.c_str(), b.name, refitted.stats().sah_cost, fresh.stats().sah_cost,
                  refitted.stats().sah_cost / fresh.stats().sah_cost, median(refit_ms),
                  median(build_ms), n / median(trace_refit) / 1e3, n / median(trace_fresh) / 1e3,
                  payoff, wrong);
      std::fflush(stdout);
    }
  }
  return total;
}

}  // namespace

int run_stability_bench(const std::vector<std::string>& args) {
  bool quick = false;
  std::vector<std::string> filters;
  for (std::size_t i = 0; i < args.size(); ++i) {
    if (args[i] == "--quick") {
      quick = true;
    } else if (args[i] == "--case" && i + 1 < args.size()) {
      filters.push_back(args[++i]);
    } else {
      std::cerr << "clbvh bench --stability: unknown argument " << args[i]
                << "\nusage: clbvh bench --stability [--quick] [--case SUBSTRING]...\n";
      return 2;
    }
  }
  Context ctx;
  const int repeats = quick ? 3 : 5;
  std::printf("## Stability (`clbvh bench --stability`%s) on %s\n", quick ? " --quick" : "",
              ctx.device_name().c_str());
  std::size_t wrong = case_tables(ctx, filters, repeats);
  if (filters.empty() || wanted("refit", filters)) wrong += refit_table(ctx, repeats);
  std::printf("\ntotal mismatches against the oracle: %zu\n", wrong);
  return wrong == 0 ? 0 : 1;
}

}  // namespace clbvh::bench
