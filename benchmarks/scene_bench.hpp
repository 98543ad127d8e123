// The scene benchmark behind `clbvh bench` (see benchmarks/README.md for the JSON schema).
#pragma once

#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::bench {

struct BenchArgs {
  bool quick = false;              // 256x256 rays, one work-group size, demo + three shared scenes
  bool skip_shared = false;        // only the embedded scenes
  bool sweep = true;               // also the work-group sweep (benchmarks/tune_bench.hpp)
  std::string shared_scenes;       // folder of OBJ files (--scenes, CLBVH_SCENES or the default)
  std::vector<std::string> files;  // explicit OBJ files instead of the default scene list
};

int run_scene_bench(const BenchArgs& args);

}  // namespace clbvh::bench
