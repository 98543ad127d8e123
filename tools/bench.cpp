#include <cstdlib>
#include <iostream>

#include "benchmarks/build_bench.hpp"
#include "benchmarks/scene_bench.hpp"
#include "benchmarks/sort_bench.hpp"
#include "benchmarks/stability_bench.hpp"
#include "tools/commands.hpp"

namespace clbvh::tools {

int run_bench(const std::vector<std::string>& args) {
  if (!args.empty() && args[0] == "sort") {
    return bench::run_sort_bench(std::vector<std::string>(args.begin() + 1, args.end()));
  }
  if (!args.empty() && args[0] == "build") {
    return bench::run_build_bench(std::vector<std::string>(args.begin() + 1, args.end()));
  }
  if (!args.empty() && (args[0] == "--stability" || args[0] == "stability")) {
    return bench::run_stability_bench(std::vector<std::string>(args.begin() + 1, args.end()));
  }
  bench::BenchArgs b;
  const char* env = std::getenv("CLBVH_SCENES");
  b.shared_scenes = env ? env : CLBVH_DEFAULT_SCENES_DIR;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "scenes") continue;
    if (a == "--quick") {
      b.quick = true;
    } else if (a == "--no-sweep") {
      b.sweep = false;
    } else if (a == "--no-shared") {
      b.skip_shared = true;
    } else if (a == "--scenes" && i + 1 < args.size()) {
      b.shared_scenes = args[++i];
    } else if (!a.empty() && a[0] == '-') {
      std::cerr
          << "clbvh bench: unknown option " << a
          << "\nusage: clbvh bench [scenes] [--quick] [--no-shared] [--no-sweep] [--scenes DIR] "
             "[file.obj...] | clbvh bench sort [--quick] ... | clbvh bench build ...\n";
      return 2;
    } else {
      b.files.push_back(a);
    }
  }
  return bench::run_scene_bench(b);
}

}  // namespace clbvh::tools
