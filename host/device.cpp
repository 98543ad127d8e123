// Device choice: every device of every platform, a GPU first, else a CPU (PoCL), unless
// ContextOptions::device or the CLBVH_DEVICE environment variable names one.
#include "host/device.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <sstream>

#include "host/cl.hpp"

namespace clbvh::detail {
namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\0' || std::isspace(static_cast<unsigned char>(s.back())))) {
    s.pop_back();
  }
  return s;
}

template <cl_int Name, class Object>
auto info(const Object& object, std::string_view what) {
  cl_int code = CL_SUCCESS;
  auto value = object.template getInfo<Name>(&code);
  check(code, "clGet*Info", what);
  return value;
}

DeviceType to_type(cl_device_type type) {
  if (type & CL_DEVICE_TYPE_GPU) return DeviceType::Gpu;
  if (type & CL_DEVICE_TYPE_CPU) return DeviceType::Cpu;
  return DeviceType::Other;
}

}  // namespace

std::string_view type_name(DeviceType type) {
  switch (type) {
    case DeviceType::Cpu: return "CPU";
    case DeviceType::Gpu: return "GPU";
    case DeviceType::Other: return "other";
  }
  return "other";
}

std::vector<DeviceEntry> list_devices() {
  std::vector<cl::Platform> platforms;
  cl_int code = cl::Platform::get(&platforms);
  if (code == CL_PLATFORM_NOT_FOUND_KHR || (code == CL_SUCCESS && platforms.empty())) {
    throw Error(
        "no OpenCL platform found: install an OpenCL driver, e.g. PoCL for the CPU "
        "(apt-get install pocl-opencl-icd ocl-icd-opencl-dev), or check OCL_ICD_VENDORS",
        ErrorKind::Device);
  }
  check(code, "clGetPlatformIDs", "listing OpenCL platforms");
  std::vector<DeviceEntry> entries;
  for (std::size_t p = 0; p < platforms.size(); ++p) {
    std::vector<cl::Device> devices;
    code = platforms[p].getDevices(CL_DEVICE_TYPE_ALL, &devices);
    if (code == CL_DEVICE_NOT_FOUND) continue;  // a platform without devices is not an error
    check(code, "clGetDeviceIDs", "listing the devices of a platform");
    for (std::size_t d = 0; d < devices.size(); ++d) {
      DeviceEntry entry;
      entry.platform = platforms[p];
      entry.device = devices[d];
      entry.platform_index = p;
      entry.device_index = d;
      entry.platform_name = trim(info<CL_PLATFORM_NAME>(platforms[p], "reading CL_PLATFORM_NAME"));
      entry.device_name = trim(info<CL_DEVICE_NAME>(devices[d], "reading CL_DEVICE_NAME"));
      entry.type = to_type(info<CL_DEVICE_TYPE>(devices[d], "reading CL_DEVICE_TYPE"));
      entries.push_back(std::move(entry));
    }
  }
  if (entries.empty()) {
    throw Error(
        "OpenCL platforms exist but offer no device: install an OpenCL driver, e.g. PoCL for "
        "the CPU (apt-get install pocl-opencl-icd)",
        ErrorKind::Device);
  }
  return entries;
}

std::string selector_from(const ContextOptions& options) {
  if (!options.device.empty()) return options.device;
  if (const char* env = std::getenv("CLBVH_DEVICE")) return env;
  return {};
}

Choice choose_device(const std::vector<DeviceEntry>& entries, std::string_view selector,
                     std::string_view source) {
  auto first_of = [&](DeviceType type) -> const DeviceEntry* {
    for (const auto& e : entries)
      if (e.type == type) return &e;
    return nullptr;
  };
  auto available = [&] {
    std::ostringstream out;
    for (const auto& e : entries)
      out << "\n  " << e.device_name << " (" << type_name(e.type) << ", " << e.platform_name << ")";
    return out.str();
  };
  const std::string wanted = lower(selector);
  if (wanted.empty()) {
    if (const auto* gpu = first_of(DeviceType::Gpu)) return {*gpu, "the first GPU found"};
    if (const auto* cpu = first_of(DeviceType::Cpu)) {
      return {*cpu, "no GPU found, so the first CPU device"};
    }
    return {entries.front(), "no GPU or CPU device found, so the first device"};
  }
  const std::string reason = std::string(source) + "=" + std::string(selector);
  if (wanted == "gpu" || wanted == "cpu") {
    const auto type = wanted == "gpu" ? DeviceType::Gpu : DeviceType::Cpu;
    if (const auto* e = first_of(type)) return {*e, reason};
    throw Error(ErrorKind::InvalidArgument,
                std::string(source) + "=" + std::string(selector) + " but no " +
                    std::string(type_name(type)) + " device exists; devices found:" + available(),
                std::string(source), std::string(selector));
  }
  for (const auto& e : entries) {
    if (lower(e.device_name).find(wanted) != std::string::npos) return {e, reason};
  }
  throw Error(ErrorKind::InvalidArgument,
              std::string(source) + "=" + std::string(selector) +
                  " matches no OpenCL device (give 'cpu', 'gpu' or part of a device name); "
                  "devices found:" +
                  available(),
              std::string(source), std::string(selector));
}

}  // namespace clbvh::detail
