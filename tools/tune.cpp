#include <cstdlib>
#include <iostream>

#include "benchmarks/tune_bench.hpp"
#include "tools/commands.hpp"

namespace clbvh::tools {

int run_tune(const std::vector<std::string>& args) {
  bench::TuneArgs t;
  const char* env = std::getenv("CLBVH_SCENES");
  t.shared_scenes = env ? env : CLBVH_DEFAULT_SCENES_DIR;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--quick") {
      t.quick = true;
    } else if (a == "--dry-run") {
      t.write = false;
    } else if (a == "--out" && i + 1 < args.size()) {
      t.out = args[++i];
    } else if (a == "--kernel" && i + 1 < args.size()) {
      t.only.push_back(args[++i]);
    } else if (a == "--list") {
      for (const auto& k : bench::sweep_keys()) std::cout << k << "\n";
      return 0;
    } else if (!a.empty() && a[0] != '-' && t.scene.empty()) {
      t.scene = a;
    } else {
      std::cerr << "clbvh tune: unknown option " << a
                << "\nusage: clbvh tune [scene.obj] [--quick] [--out FILE] [--dry-run] "
                   "[--kernel KEY]... [--list]\n";
      return 2;
    }
  }
  return bench::run_tune(t);
}

}  // namespace clbvh::tools
