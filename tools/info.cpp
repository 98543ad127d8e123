#include <iostream>

#include "clbvh/clbvh.hpp"
#include "tools/commands.hpp"

namespace clbvh::tools {

int run_info(const std::vector<std::string>& /*args*/) {
  std::cout << "clbvh " << version() << "\n" << describe_platforms() << "\n";
  Context context;
  std::cout << "chosen device:\n" << context.describe();
  return 0;
}

}  // namespace clbvh::tools
