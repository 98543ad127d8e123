// The subcommands of the clbvh tool; each returns the process exit code.
#pragma once

#include <string>
#include <vector>

namespace clbvh::tools {

int run_info(const std::vector<std::string>& args);
int run_bench(const std::vector<std::string>& args);
int run_render(const std::vector<std::string>& args);
int run_tune(const std::vector<std::string>& args);
int run_verify(const std::vector<std::string>& args);

}  // namespace clbvh::tools
