// libFuzzer entry point for the OBJ reader: any bytes either give a mesh that validate()
// accepts or raise clbvh::Error. Anything else (a crash, a sanitizer report, another
// exception, an invalid mesh) is a finding.
#include <clbvh/clbvh.hpp>
#include <cstddef>
#include <cstdint>
#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  clbvh::Mesh mesh;
  try {
    mesh = clbvh::parse_obj(text, "fuzz.obj");
  } catch (const clbvh::Error&) {
    return 0;
  }
  try {
    clbvh::validate(mesh, "fuzz.obj");
  } catch (const clbvh::Error&) {
    __builtin_trap();  // parse_obj returned a mesh it should have refused
  }
  return 0;
}
