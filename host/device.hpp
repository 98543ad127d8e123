// Listing OpenCL devices and choosing one.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/cl.hpp"

namespace clbvh::detail {

/// One device of one platform, with the names used for choosing.
struct DeviceEntry {
  cl::Platform platform;
  cl::Device device;
  std::size_t platform_index = 0;
  std::size_t device_index = 0;
  std::string platform_name;
  std::string device_name;
  DeviceType type = DeviceType::Other;
};

/// A chosen device and why it was chosen.
struct Choice {
  DeviceEntry entry;
  std::string reason;
};

/// Every device of every platform. Throws Error (with a hint to install PoCL) when there is
/// no platform or no device at all.
std::vector<DeviceEntry> list_devices();

/// The selector in force: ContextOptions::device, else $CLBVH_DEVICE, else empty.
std::string selector_from(const ContextOptions& options);

/// Chooses by selector ("gpu", "cpu", or a case-insensitive substring of the device name);
/// an empty selector takes the first GPU, else the first CPU. `source` names where the
/// selector came from, for messages. Throws Error listing the devices when nothing matches.
Choice choose_device(const std::vector<DeviceEntry>& entries, std::string_view selector,
                     std::string_view source);

/// "CPU", "GPU" or "other".
std::string_view type_name(DeviceType type);
std::string_view shape_name(KernelShape shape);

}  // namespace clbvh::detail
