// The stability table behind `clbvh bench --stability` (benchmarks/README.md).
#pragma once

#include <string>
#include <vector>

namespace clbvh::bench {

/// Runs `clbvh bench --stability [--quick] [--case SUBSTRING]...` and returns the exit code (0;
/// 1 when any answer differs from the oracle; 2 for bad arguments). For every case of
/// tests/support/stability.hpp (the scenes of tests/stability_test.cpp) and every builder x
/// traversal, prints a Markdown table row to stdout: depth, SAH cost, MRays/s of trace()
/// (median of 5 calls, 3 with --quick, on the case's rays), mismatches against the
/// brute-force oracle (closest + any hit; must be 0) and what the library did (code width,
/// Auto's builder, stack kernel for Stackless, stack size). Then the refit table: SAH cost
/// after refit against a rebuild of the moved mesh (the degradation ratio), refit and build
/// times, trace speed of both trees and after how many rays the rebuild pays off. Progress
/// goes to stderr.
int run_stability_bench(const std::vector<std::string>& args);

}  // namespace clbvh::bench
