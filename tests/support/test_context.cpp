#include "tests/support/test_context.hpp"

#include <iostream>

namespace clbvh::test {

Context& test_context() {
  static Context context = [] {
    Context c;
    std::cerr << "[clbvh tests] device: " << c.device_name() << " (" << c.platform_name() << "; "
              << c.selection_reason() << ")\n";
    return c;
  }();
  return context;
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no clbvh::Error)";
}

}  // namespace clbvh::test
