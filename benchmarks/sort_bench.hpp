// The radix sort benchmark behind `clbvh bench sort`.
#pragma once

#include <string>
#include <vector>

namespace clbvh::bench {

/// Runs `clbvh bench sort [--quick] [--n N]... [--key-bits 32|64] [--variant cpu|gpu]
/// [--runs R]` and returns the exit code (0, or 2 for bad arguments). For every configuration
/// (pair count, key width, variant, digit width, work-group size, blocks) prints one JSON line
/// to stdout: the median device time of R timed sorts (default 5) after a warm-up, from the
/// first enqueue to clFinish with the unsorted pairs already on the device, beside the medians
/// of std::sort and std::stable_sort of the same pairs on the host, and whether the device
/// result equals std::stable_sort's. Progress goes to stderr. --quick runs the default
/// configurations only, skipping 64-bit keys at 2^23 and the Gpu shape above 2^20 (about 30 s
/// on 2 busy CPU cores).
int run_sort_bench(const std::vector<std::string>& args);

}  // namespace clbvh::bench
