// The clbvh command-line tool: `clbvh info`, `clbvh bench ...`.
#include <iostream>
#include <string>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "tools/commands.hpp"

namespace {

void usage(std::ostream& out) {
  out << "usage: clbvh <command> [options]\n"
         "  info             list OpenCL platforms and devices, the chosen one and its limits\n"
         "  render [scene.obj] [--out DIR] [--size N] [--inside|--outside] [--max-leaf K]\n"
         "                   build, render primary + shadow rays, write shaded and heat-map PNGs\n"
         "  bench [--quick] [--no-shared] [--no-sweep] [--scenes DIR] [file.obj...]\n"
         "                   scene benchmark: build and trace figures per scene, Embree beside\n"
         "                   them when installed, then the work-group sweep; JSON lines\n"
         "  bench sort       radix sort benchmark (JSON lines on stdout; --quick for a short run)\n"
         "  tune [scene.obj] [--quick] [--out FILE] [--dry-run] [--kernel KEY]... [--list]\n"
         "                   work-group sweep of every kernel; writes the per-device tuning\n"
         "                   file every Context loads (default ~/.cache/clbvh/<device>.tune)\n"
         "  verify [--tiny]  every builder x traversal, the sort and the Morton codes against\n"
         "                   the oracle on small adversarial scenes, on the chosen device\n"
         "environment: CLBVH_DEVICE=cpu|gpu|<part of a device name> picks the device;\n"
         "             CLBVH_KERNEL_SHAPE=cpu|gpu forces the kernel shape;\n"
         "             CLBVH_TUNING_FILE=<path> replaces the tuning file's default location\n";
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::vector<std::string> args(argv + 1, argv + argc);
    if (args.empty() || args[0] == "-h" || args[0] == "--help") {
      usage(std::cout);
      return args.empty() ? 2 : 0;
    }
    const std::string command = args[0];
    args.erase(args.begin());
    if (command == "info") return clbvh::tools::run_info(args);
    if (command == "bench") return clbvh::tools::run_bench(args);
    if (command == "render") return clbvh::tools::run_render(args);
    if (command == "tune") return clbvh::tools::run_tune(args);
    if (command == "verify") return clbvh::tools::run_verify(args);
    std::cerr << "clbvh: unknown command '" << command << "'\n";
    usage(std::cerr);
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "clbvh: error: " << e.what() << "\n";
    return 1;
  }
}
