// The build benchmark behind `clbvh bench build` (see benchmarks/README.md for the JSON schema).
#pragma once

#include <string>
#include <vector>

namespace clbvh::bench {

/// Runs `clbvh bench build [--runs R] [--soup N]... [file.obj...]` and returns the exit code
/// (0, or 2 for bad arguments). Scenes: a random soup of N triangles per --soup
/// (scenes::random_soup(N, 1, 0.05)), then the files; none given: a soup of 2^20 triangles.
/// Per scene, R rounds (default 9) after a warm-up, each building once with every builder
/// (Apetrei, HLBVH, Implicit with auto and 1, 2, 4, 8 primitives per leaf) in turn, so that
/// the builders share the machine's load; one JSON line per (scene, builder) to stdout with
/// medians of build_ms and of every stage, the tree's figures and the ratios to Apetrei.
int run_build_bench(const std::vector<std::string>& args);

}  // namespace clbvh::bench
