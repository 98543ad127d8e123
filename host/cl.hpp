// The OpenCL C++ bindings as the library uses them, and the error check every call goes through.
#pragma once

#include <CL/opencl.hpp>

#include <string_view>

#include "clbvh/clbvh.hpp"

namespace clbvh::detail {

/// The name of an OpenCL error code, e.g. "CL_OUT_OF_RESOURCES" for -5.
std::string_view error_name(cl_int code);

/// The ErrorKind of an OpenCL error code: OutOfMemory, DeviceLimit, KernelBuild or Device.
ErrorKind error_kind(cl_int code);

/// Throws Error("<call> failed with <NAME> (<code>) while <what>") of error_kind(code).
[[noreturn]] void throw_cl_error(cl_int code, std::string_view call, std::string_view what);

/// Checks the result of an OpenCL call: `check(queue.finish(), "clFinish", "sorting keys")`.
inline void check(cl_int code, std::string_view call, std::string_view what = {}) {
  if (code != CL_SUCCESS) throw_cl_error(code, call, what);
}

}  // namespace clbvh::detail
