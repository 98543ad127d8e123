// The work-group sweep behind `clbvh tune` and the `wg_sweep` lines of `clbvh bench`: every
// kernel timed over local sizes 1, 2, 4, ... up to the device and kernel maximum, plus NULL
// (the runtime's choice) where the call site allows it, each size with the other kernels at
// their defaults. Schema: benchmarks/README.md.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"

namespace clbvh::bench {

struct TuneArgs {
  bool quick = false;             // fewer repeats and rays, sizes 1, 4, 16, ... (every 2nd power)
  std::string scene;              // OBJ file to tune on; empty: bunny from the shared scenes, else
                                  // an icosphere of 81,920 triangles
  std::string shared_scenes;      // folder of the shared scenes
  std::string out;                // tuning file to write; empty: the Context's default path
  bool write = true;              // false: measure and print only (the benchmark)
  std::vector<std::string> only;  // kernel keys to sweep (empty: all)
};

/// Runs the sweep on the default device (CLBVH_DEVICE honoured): one JSON line per kernel and
/// size, one summary line per kernel, one line per workload comparing the whole tuned
/// configuration with the defaults; writes the tuning file when args.write. Returns 0.
int run_tune(const TuneArgs& args);

/// The keys of the sweep, in order (for `clbvh tune --list`).
std::vector<std::string> sweep_keys();

}  // namespace clbvh::bench
