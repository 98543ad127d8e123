// `clbvh verify`: the oracle-agreement set (lib/verify.hpp) on the chosen device, one line per
// builder and traversal, sort variant and Morton shape; exit code 1 when any line fails.
#include "lib/verify.hpp"

#include <chrono>
#include <cstdio>
#include <iostream>

#include "clbvh/clbvh.hpp"
#include "host/context_impl.hpp"
#include "tools/commands.hpp"

namespace clbvh::tools {

int run_verify(const std::vector<std::string>& args) {
  detail::VerifyScale scale = detail::VerifyScale::Small;
  for (const std::string& arg : args) {
    if (arg == "--tiny") {
      scale = detail::VerifyScale::Tiny;
    } else {
      std::cerr << "clbvh verify: unknown option '" << arg << "' (known: --tiny)\n";
      return 2;
    }
  }
  Context context;
  std::cout << context.describe() << "\n";
  const auto start = std::chrono::steady_clock::now();
  std::size_t failed = 0;
  const auto results = detail::verify(context, scale, [&](const detail::VerifyResult& r) {
    failed += !r.passed();
    std::printf("%-4s  %-7s %-62s %8zu checked", r.passed() ? "pass" : "FAIL", r.group.c_str(),
                r.name.c_str(), r.checked);
    if (r.wrong != 0) std::printf(", %zu wrong", r.wrong);
    std::printf("\n");
    if (!r.error.empty()) std::printf("      error: %s\n", r.error.c_str());
    if (!r.first_wrong.empty()) std::printf("      first difference: %s\n", r.first_wrong.c_str());
    std::fflush(stdout);
  });
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf("\n%zu of %zu passed in %.1f s on %s (kernel shape %s)\n", results.size() - failed,
              results.size(), seconds, context.impl().device_name().c_str(),
              context.kernel_shape() == KernelShape::Cpu ? "cpu" : "gpu");
  return failed == 0 ? 0 : 1;
}

}  // namespace clbvh::tools
