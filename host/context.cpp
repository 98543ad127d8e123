// clbvh::Context and its implementation: device set-up, program build and cache, buffers,
// launches.
#include <pthread.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <vector>

#include "host/context_impl.hpp"
#include "host/device.hpp"
#include "host/embedded.hpp"

namespace clbvh {
namespace detail {
namespace {

std::string_view embedded(std::string_view name) {
  for (const auto& file : embedded_files()) {
    if (file.name == name) return file.source;
  }
  throw Error("kernel file kernels/" + std::string(name) + " is not embedded in this build",
              ErrorKind::KernelBuild);
}

// `name`'s text with every line `#include "path"` replaced by that embedded file (a path
// relative to the including file's folder, else to kernels/), expanded in turn: the sources
// are embedded, so the device compiler has no folder to search. A file is expanded at each
// include, as a preprocessor would (the shared headers have include guards; the lane bodies
// of math/ are meant to be included several times); #line keeps build logs naming the real
// file and line. Other #include lines (<...>, the C++ side of the shared headers) stay.
void expand_includes(std::string_view name, int depth, std::string& out) {
  if (depth > 16) {
    throw Error("kernel file kernels/" + std::string(name) + ": includes nested too deep",
                ErrorKind::KernelBuild);
  }
  const std::string_view text = embedded(name);
  const std::size_t slash = name.rfind('/');
  const std::string folder(slash == std::string_view::npos ? "" : name.substr(0, slash + 1));
  out += "#line 1 \"" + std::string(name) + "\"\n";
  std::size_t line = 1;
  for (std::size_t at = 0; at < text.size(); ++line) {
    const std::size_t end = std::min(text.find('\n', at), text.size());
    const std::string_view row = text.substr(at, end - at);
    at = end + 1;
    constexpr std::string_view kInclude = "#include \"";
    if (row.starts_with(kInclude) && row.size() > kInclude.size() + 1 && row.back() == '"') {
      const std::string path(row.substr(kInclude.size(), row.size() - kInclude.size() - 1));
      const bool local = std::ranges::any_of(
          embedded_files(), [&](const EmbeddedFile& f) { return f.name == folder + path; });
      expand_includes(local ? folder + path : path, depth + 1, out);
      out += "#line " + std::to_string(line + 1) + " \"" + std::string(name) + "\"\n";
      continue;
    }
    out += row;
    out += '\n';
  }
}

std::string device_source(std::string_view file) {
  // Shared headers first, then the program, each with what it includes.
  std::string source;
  for (std::string_view header : {"types.h", "common.h"}) expand_includes(header, 0, source);
  expand_includes(file, 0, source);
  return source;
}

std::string format_bytes(std::size_t bytes) {
  std::ostringstream out;
  if (bytes >= (std::size_t{1} << 30)) {
    out << static_cast<double>(bytes) / static_cast<double>(std::size_t{1} << 30) << " GiB";
  } else if (bytes >= (std::size_t{1} << 20)) {
    out << static_cast<double>(bytes) / static_cast<double>(std::size_t{1} << 20) << " MiB";
  } else {
    out << bytes << " bytes";
  }
  return out.str();
}

template <cl_int Name>
auto device_info(const cl::Device& device, std::string_view what) {
  cl_int code = CL_SUCCESS;
  auto value = device.getInfo<Name>(&code);
  check(code, "clGetDeviceInfo", what);
  return value;
}

// Mesa's llvmpipe (behind Rusticl and Clover) runs a work-group as one loop nest over its
// items, counts the nest's loop iterations, all loops together, and leaves every loop once the
// count reaches its limit (65535 in Mesa 22.3), with no error: a long loop silently does part
// of its work, and so do the loops of the group's other items that follow it. This probe runs
// one loop past any such limit and returns where it stopped, or SIZE_MAX. Only Mesa's
// platforms are probed (one tiny program build); tests/data/mesa_loop_limit.cl reproduces the
// behaviour for a whole group (Portability.LoopLimitAsReproduced).
//
// The same launch tells whether the device's profiling timestamps can be used: Rusticl in
// Mesa 22.3 reports the same two values (2 and 3) as CL_PROFILING_COMMAND_START and _END of
// every command, so a device time read from them is 1 ns or 0. The probe's loop of a million
// dependent additions takes far longer than 1 us on any device.
struct MesaProbe {
  std::size_t loop_limit = SIZE_MAX;
  bool profiling = true;
};

MesaProbe probe_mesa(const cl::Context& context, const cl::Device& device, cl::CommandQueue& queue,
                     std::string_view platform) {
  if (platform.find("rusticl") == std::string_view::npos &&
      platform.find("Clover") == std::string_view::npos) {
    return {};
  }
  constexpr cl_uint kTrips = 1u << 20;
  const char* source =
      "__kernel void clbvh_loop_probe(__global uint* out, uint trips) {\n"
      "  uint count = 0;\n"
      "  for (uint i = 0; i < trips; ++i) count += 1u + (out[1] & i);\n"
      "  out[0] = count;\n"
      "}\n";
  cl_int code = CL_SUCCESS;
  cl::Program program(context, source, false, &code);
  check(code, "clCreateProgramWithSource", "loading the loop-limit probe");
  check(program.build(std::vector<cl::Device>{device}, "-cl-std=CL1.2"), "clBuildProgram",
        "building the loop-limit probe");
  cl::Kernel kernel(program, "clbvh_loop_probe", &code);
  check(code, "clCreateKernel", "creating the loop-limit probe");
  const cl_uint zeros[2] = {0, 0};
  cl::Buffer out(context, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, sizeof zeros,
                 const_cast<cl_uint*>(zeros), &code);
  check(code, "clCreateBuffer", "allocating the loop-limit probe");
  check(kernel.setArg(0, out), "clSetKernelArg", "the loop-limit probe");
  check(kernel.setArg(1, kTrips), "clSetKernelArg", "the loop-limit probe");
  cl::Event run;
  check(queue.enqueueNDRangeKernel(kernel, cl::NullRange, cl::NDRange(1), cl::NDRange(1), nullptr,
                                   &run),
        "clEnqueueNDRangeKernel", "running the loop-limit probe");
  cl_uint count = 0;
  check(queue.enqueueReadBuffer(out, CL_TRUE, 0, sizeof count, &count), "clEnqueueReadBuffer",
        "reading the loop-limit probe");
  cl_ulong start = 0, end = 0;
  MesaProbe probe;
  probe.profiling = run.getProfilingInfo(CL_PROFILING_COMMAND_START, &start) == CL_SUCCESS &&
                    run.getProfilingInfo(CL_PROFILING_COMMAND_END, &end) == CL_SUCCESS &&
                    end > start && end - start >= 1000;
  probe.loop_limit = count < kTrips ? count : SIZE_MAX;
  return probe;
}

KernelShape shape_from_environment() {
  const char* env = std::getenv("CLBVH_KERNEL_SHAPE");
  if (env == nullptr || *env == '\0') return KernelShape::Auto;
  std::string value(env);
  for (char& c : value) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (value == "cpu") return KernelShape::Cpu;
  if (value == "gpu") return KernelShape::Gpu;
  throw Error(ErrorKind::InvalidArgument,
              "CLBVH_KERNEL_SHAPE=" + std::string(env) + " is not cpu or gpu", "CLBVH_KERNEL_SHAPE",
              env, "cpu or gpu");
}

// Private bytes per work-item that PoCL's CPU drivers (3.1) keep on a worker thread's stack
// for a work-group of kernel `name` built with `defines`. PoCL runs a work-group as a loop
// over its work-items on one worker thread, and keeps a copy of each work-item's private
// arrays per work-item of the group (the work-group function's context data: Jaaskelainen et
// al. 2015, "pocl: A Performance-Portable OpenCL Implementation", IJPP 43(5)), on its stack,
// so a group needs about local size x these bytes of it; beyond that it overwrites the
// neighbouring memory and the process dies. PoCL 3.1 reports CL_KERNEL_PRIVATE_MEM_SIZE as
// 1024 for every kernel alike, so the figures come from measurement instead: the largest
// local size that ran, and the smallest that crashed, with the workers' stack set to 1 MiB
// and 4 MiB (pthread_setattr_default_np before the platform starts; 81,920 triangles),
// rounded up by 3-10%. STACK_SIZE, the traversal stack's entries, adds its bytes per entry.
// Every kernel not listed ran groups of 4096 on a 1 MiB stack (under 256 bytes per item).
std::size_t pocl_private_bytes(std::string_view name, std::string_view defines) {
  std::size_t entries = 64;  // STACK_SIZE's default in trace/stack.h
  if (const auto at = defines.find("-DSTACK_SIZE="); at != std::string_view::npos) {
    const char* first = defines.data() + at + 13;
    std::from_chars(first, defines.data() + defines.size(), entries);
  }
  const bool wide = defines.find("-DCLBVH_STACK_WIDE=1") != std::string_view::npos;
  // 88 ran and 92 crashed on 1 MiB, 352 and 368 on 4 MiB, 720 and 730 on 8 MiB (3 runs each):
  // 11.4-11.9 KB (three arrays of 64 boxes and costs, the gather's 64 vertex triples).
  if (name == "oibvh_build") return 12288;
  // 124 and 128 on 1 MiB: 8.2-8.5 KB (CLBVH_APETREI_MAX_CHUNK nodes of 64 bytes).
  if (name == "apetrei_build") return 9216;
  // 640 and 672 on 1 MiB with 64 entries: 1.56-1.64 KB (8 lanes of rays and hits).
  if (name.starts_with("traverse_packet_")) return 1152 + 8 * entries;
  // 2816 and 2944 on 1 MiB with 64 entries: 356-372 bytes.
  if (name.starts_with("traverse_stack_implicit_")) return 160 + 4 * entries;
  // Wide: 992 and 1024 on 1 MiB, 3968 and 4096 on 4 MiB, with 64 entries: 1.02-1.06 KB
  // (12-byte entries); binary: 2688 and 2816 on 1 MiB, 372-390 bytes (4-byte entries).
  if (name.starts_with("traverse_stack_")) return wide ? 320 + 12 * entries : 160 + 4 * entries;
  // 3712 and 3840 on 1 MiB: 273-282 bytes; hlbvh_top_group 3584 and 3712: 282-292 bytes.
  if (name.starts_with("morton_bounds_") || name == "hlbvh_top_group") return 320;
  return 256;
}

// The stack of PoCL's worker threads: PoCL 3.1's pthread driver creates them with default
// attributes (pthread_create with no attribute object), so they get the process's default
// thread stack: glibc's is RLIMIT_STACK at start (8 MiB by default), or 2 MiB where that is
// unlimited. The frames around the work-group loop keep a part of it.
std::size_t pocl_worker_stack() {
  std::size_t bytes = std::size_t{2} << 20;
#ifdef __GLIBC__
  pthread_attr_t attr;
  if (pthread_getattr_default_np(&attr) == 0) {
    std::size_t size = 0;
    if (pthread_attr_getstacksize(&attr, &size) == 0 && size != 0) bytes = size;
    pthread_attr_destroy(&attr);
  }
#endif
  return bytes;
}
constexpr std::size_t kPoclStackReserve = std::size_t{256} << 10;

}  // namespace

std::string_view shape_name(KernelShape shape) {
  switch (shape) {
    case KernelShape::Auto:
      return "auto";
    case KernelShape::Cpu:
      return "cpu";
    case KernelShape::Gpu:
      return "gpu";
  }
  return "unknown";
}

// ContextOptions::build_options come last in every build's options, so a last word that takes
// the next word as its argument has none: PoCL 3.1's clBuildProgram then reads past the end of
// the option list and crashes (a trailing "-I" or "-D", alone or after other options; found by
// tests/option_sweep_test.cpp). Refused here for every implementation.
namespace {
void check_build_options(const std::string& extra) {
  std::istringstream words(extra);
  std::string last;
  for (std::string word; words >> word;) last = word;
  if (last == "-I" || last == "-D") {
    throw Error(
        ErrorKind::InvalidArgument,
        "ContextOptions::build_options \"" + extra + "\" ends in " + last + " without its argument",
        "ContextOptions::build_options", extra);
  }
}
}  // namespace

ContextImpl::ContextImpl(const ContextOptions& options) : options_(options) {
  check_build_options(options.build_options);
  const auto entries = list_devices();
  const std::string selector = selector_from(options);
  const char* source = !options.device.empty() ? "ContextOptions::device" : "CLBVH_DEVICE";
  Choice choice = choose_device(entries, selector, source);
  platform_ = choice.entry.platform;
  device_ = choice.entry.device;
  device_name_ = choice.entry.device_name;
  platform_name_ = choice.entry.platform_name;
  type_ = choice.entry.type;
  reason_ = choice.reason;
  pocl_cpu_ = platform_name_.find("Portable Computing Language") != std::string::npos &&
              (device_.getInfo<CL_DEVICE_TYPE>() & CL_DEVICE_TYPE_CPU) != 0;

  limits_.max_alloc = device_info<CL_DEVICE_MAX_MEM_ALLOC_SIZE>(device_, "reading the alloc limit");
  limits_.global_mem = device_info<CL_DEVICE_GLOBAL_MEM_SIZE>(device_, "reading the memory size");
  limits_.local_mem = device_info<CL_DEVICE_LOCAL_MEM_SIZE>(device_, "reading the local memory");
  limits_.max_work_group =
      device_info<CL_DEVICE_MAX_WORK_GROUP_SIZE>(device_, "reading the work-group limit");
  limits_.compute_units = device_info<CL_DEVICE_MAX_COMPUTE_UNITS>(device_, "reading the CUs");
  const auto fp = device_info<CL_DEVICE_SINGLE_FP_CONFIG>(device_, "reading float caps");
  limits_.correctly_rounded_divide = (fp & CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT) != 0;
  limits_.denormals = (fp & CL_FP_DENORM) != 0;

  pool_ = std::make_shared<BufferPool>(options.buffer_pool_bytes);

  cl_int code = CL_SUCCESS;
  context_ = cl::Context(device_, nullptr, nullptr, nullptr, &code);
  check(code, "clCreateContext", "creating a context on " + device_name_);
  queue_ = cl::CommandQueue(context_, device_, CL_QUEUE_PROFILING_ENABLE, &code);
  check(code, "clCreateCommandQueue", "creating a queue on " + device_name_);
  const MesaProbe probe = probe_mesa(context_, device_, queue_, platform_name_);
  loop_limit_ = probe.loop_limit;
  profiling_ = probe.profiling;
  resolve_shape(options.kernel_shape);

  tuning_.device = device_name_;
  if (options.use_tuning) {
    tuning_path_ =
        !options.tuning_file.empty() ? options.tuning_file : default_tuning_path(device_name_);
    try {
      tuning_ = load_tuning(tuning_path_, device_name_, limits_.max_work_group, &tuning_loaded_);
    } catch (const Error& e) {
      // The message names the file and line; the option says where the path came from.
      const char* option = !options.tuning_file.empty() ? "ContextOptions::tuning_file"
                           : std::getenv("CLBVH_TUNING_FILE") != nullptr
                               ? "CLBVH_TUNING_FILE"
                               : "the default tuning file";
      throw Error(e.kind, std::string(option) + ": " + e.what(), option, tuning_path_);
    }
    tuning_.device = device_name_;
  }
}

void ContextImpl::resolve_shape(KernelShape requested) {
  if (requested != KernelShape::Auto) {
    if (requested != KernelShape::Cpu && requested != KernelShape::Gpu) {
      const std::string value = std::to_string(static_cast<int>(requested));
      throw Error(ErrorKind::InvalidArgument,
                  "ContextOptions::kernel_shape " + value + " is not Auto, Cpu or Gpu",
                  "ContextOptions::kernel_shape", value, "Auto, Cpu or Gpu");
    }
    shape_ = requested;
    shape_reason_ = "ContextOptions::kernel_shape";
    return;
  }
  if (const KernelShape env = shape_from_environment(); env != KernelShape::Auto) {
    shape_ = env;
    shape_reason_ = "CLBVH_KERNEL_SHAPE";
    return;
  }
  if (type_ != DeviceType::Cpu) {
    shape_ = KernelShape::Gpu;
    shape_reason_ = std::string("a ") + std::string(type_name(type_)) + " device";
  } else if (loop_limit_ != SIZE_MAX) {
    shape_ = KernelShape::Gpu;
    shape_reason_ = "a CPU device that stops loops after " + std::to_string(loop_limit_) +
                    " iterations, where the gpu shape's loops are short";
  } else {
    shape_ = KernelShape::Cpu;
    shape_reason_ = "a CPU device";
  }
}

std::size_t ContextImpl::local_size(cl::Kernel& kernel, std::string_view key, std::size_t fallback,
                                    bool runtime_ok) {
  const auto it = tuning_.sizes.find(key);
  if (it == tuning_.sizes.end()) return fit_local(kernel, fallback);
  if (it->second == kRuntimeLocal) return runtime_ok ? kRuntimeLocal : fit_local(kernel, fallback);
  return fit_local(kernel, it->second);
}

const ContextImpl::LaunchLimit& ContextImpl::launch_limit(cl::Kernel& kernel) {
  if (auto it = launch_limits_.find(kernel()); it != launch_limits_.end()) return it->second;
  cl_int code = CL_SUCCESS;
  const std::size_t wg = kernel.getWorkGroupInfo<CL_KERNEL_WORK_GROUP_SIZE>(device_, &code);
  check(code, "clGetKernelWorkGroupInfo", "reading the work-group limit of " + kernel_name(kernel));
  LaunchLimit limit;
  limit.max_local = std::min(wg, limits_.max_work_group);
  limit.reason =
      wg <= limits_.max_work_group ? "CL_KERNEL_WORK_GROUP_SIZE" : "CL_DEVICE_MAX_WORK_GROUP_SIZE";
  if (const auto p = private_bytes_.find(kernel()); pocl_cpu_ && p != private_bytes_.end()) {
    const std::size_t stack = pocl_worker_stack();
    const std::size_t usable =
        stack > 2 * kPoclStackReserve ? stack - kPoclStackReserve : stack / 2;
    const std::size_t fits = std::max<std::size_t>(1, usable / p->second);
    if (fits < limit.max_local) {
      limit.max_local = fits;
      limit.reason = "PoCL's worker stack of " + format_bytes(stack) + " holds " +
                     std::to_string(fits) + " work-items of " + std::to_string(p->second) +
                     " private bytes";
    }
  }
  limit.max_local = std::max<std::size_t>(1, limit.max_local);
  return launch_limits_.emplace(kernel(), std::move(limit)).first->second;
}

void check_explicit_local(const ContextImpl& ctx, std::size_t size, std::string_view call,
                          std::string_view option) {
  const std::size_t max = ctx.limits().max_work_group;
  if (size == 0 || size <= max) return;
  throw Error(ErrorKind::DeviceLimit,
              std::string(call) + ": " + std::string(option) + " " + std::to_string(size) +
                  " exceeds the largest work-group " + ctx.device_name() + " runs, " +
                  std::to_string(max) + " (CL_DEVICE_MAX_WORK_GROUP_SIZE)",
              std::string(option), std::to_string(size), std::to_string(max));
}

ContextImpl::LaunchLimit ContextImpl::least_launch_limit(const std::vector<std::string>& prefixes) {
  LaunchLimit least;
  for (auto& [key, kernel] : kernels_) {
    const std::string_view name = std::string_view(key).substr(key.rfind('\n') + 1);
    const bool match = std::any_of(prefixes.begin(), prefixes.end(),
                                   [&](const std::string& p) { return name.starts_with(p); });
    if (!match) continue;
    const LaunchLimit& limit = launch_limit(kernel);
    if (least.max_local == 0 || limit.max_local < least.max_local) {
      least = limit;
      least.reason = std::string(name) + ": " + limit.reason;
    }
  }
  return least;
}

std::size_t ContextImpl::fit_local(cl::Kernel& kernel, std::size_t wanted) {
  const std::size_t max = launch_limit(kernel).max_local;
  if (wanted == kRuntimeLocal || wanted <= max) return std::max<std::size_t>(1, wanted);
  // std::bit_floor(max) is a multiple of any power-of-two preferred multiple up to it.
  return std::bit_floor(max);
}

void ContextImpl::set_local_size(std::string_view key, std::size_t size) {
  if (size == 0) throw Error("set_local_size(" + std::string(key) + "): 0 is not a size");
  tuning_.sizes[std::string(key)] = size;
}

std::map<std::string, ContextImpl::KernelTime> ContextImpl::kernel_times() {
  finish("timing kernels");
  std::map<std::string, KernelTime> out;
  for (const auto& [name, local, event, host_ms] : recorded_) {
    KernelTime& t = out[name];
    if (profiling_) {
      cl_ulong start = 0, end = 0;
      check(event.getProfilingInfo(CL_PROFILING_COMMAND_START, &start), "clGetEventProfilingInfo",
            "reading the start of " + name);
      check(event.getProfilingInfo(CL_PROFILING_COMMAND_END, &end), "clGetEventProfilingInfo",
            "reading the end of " + name);
      t.ms += end > start ? static_cast<double>(end - start) * 1e-6 : 0.0;
    } else {
      t.ms += host_ms;
    }
    ++t.launches;
    t.local = local;
  }
  recorded_.clear();
  return out;
}

std::string ContextImpl::build_options(std::string_view defines) const {
  // OpenCL C 1.2 so that what a GPU driver rejects fails here too; never fast-relaxed or
  // finite-math (they break the slab test). Correctly rounded divide where the device offers
  // it, so 1/d and the Morton scale match the CPU reference bit for bit.
  std::string opts = "-cl-std=CL1.2";
  // Elsewhere clbvh_div (kernels/common.h) corrects each quotient from its exact residual.
  opts += limits_.correctly_rounded_divide ? " -cl-fp32-correctly-rounded-divide-sqrt"
                                           : " -DCLBVH_DIVIDE_FIXUP";
  opts += shape_ == KernelShape::Gpu ? " -DCLBVH_GPU=1" : " -DCLBVH_GPU=0";
  // The handshake of the bottom-up builds through plain stores and fences instead of atomic
  // words (kernels/build/handshake.h, mail_put): only where it was verified and the atomics cost
  // most, CPU-shaped kernels on PoCL.
  if (shape_ == KernelShape::Cpu && platform_name_ == "Portable Computing Language")
    opts += " -DCLBVH_FENCED_HANDSHAKE=1";
  if (!defines.empty()) opts += " " + std::string(defines);
  if (!options_.build_options.empty()) opts += " " + options_.build_options;
  return opts;
}

cl::Program& ContextImpl::program(std::string_view file, std::string_view defines) {
  std::string key = std::string(file) + '\n' + std::string(defines);
  if (auto it = programs_.find(key); it != programs_.end()) return it->second;

  const std::string source = device_source(file);
  cl_int code = CL_SUCCESS;
  cl::Program program(context_, source, false, &code);
  check(code, "clCreateProgramWithSource", "loading kernels/" + std::string(file));
  const std::string opts = build_options(defines);
  code = program.build(std::vector<cl::Device>{device_}, opts.c_str());
  if (code != CL_SUCCESS) {
    cl_int log_code = CL_SUCCESS;
    std::string log = program.getBuildInfo<CL_PROGRAM_BUILD_LOG>(device_, &log_code);
    // Extra options of the caller's are the likeliest cause: name them.
    const bool extra = !options_.build_options.empty();
    throw Error(ErrorKind::KernelBuild,
                "building kernels/" + std::string(file) + " for " + device_name_ + " failed with " +
                    std::string(error_name(code)) + " (options: " + opts +
                    (extra ? "; ContextOptions::build_options \"" + options_.build_options + "\""
                           : std::string()) +
                    "); build log:\n" + log,
                extra ? "ContextOptions::build_options" : "", options_.build_options);
  }
  return programs_.emplace(std::move(key), std::move(program)).first->second;
}

cl::Kernel& ContextImpl::kernel(std::string_view file, std::string_view name,
                                std::string_view defines) {
  std::string key = std::string(file) + '\n' + std::string(defines) + '\n' + std::string(name);
  if (auto it = kernels_.find(key); it != kernels_.end()) return it->second;
  cl::Program* prog_ptr = nullptr;
  try {
    prog_ptr = &program(file, defines);
  } catch (const Error& e) {
    // Name the kernel that needed the program: one file holds several kernels.
    throw Error(e.kind, "kernel " + std::string(name) + ": " + e.what(), e.option, e.value,
                e.limit);
  }
  cl::Program& prog = *prog_ptr;
  cl_int code = CL_SUCCESS;
  cl::Kernel k(prog, std::string(name).c_str(), &code);
  check(code, "clCreateKernel",
        "creating kernel " + std::string(name) + " of kernels/" + std::string(file));
  if (pocl_cpu_) private_bytes_[k()] = pocl_private_bytes(name, build_options(defines));
  return kernels_.emplace(std::move(key), std::move(k)).first->second;
}

std::size_t ContextImpl::alloc_limit() const {
  std::size_t limit = limits_.max_alloc;
  if (options_.max_alloc_bytes != 0 && options_.max_alloc_bytes < limit) {
    limit = options_.max_alloc_bytes;
  }
  return limit;
}

bool BufferPool::take(std::size_t bytes, Buffer& out) {
  // The newest first: the buffer a rebuild of the same mesh just gave back.
  for (auto it = buffers_.rbegin(); it != buffers_.rend(); ++it) {
    if (it->capacity != bytes) continue;
    out = std::move(*it);
    buffers_.erase(std::next(it).base());
    bytes_ -= bytes;
    return true;
  }
  return false;
}

void BufferPool::clear() {
  buffers_.clear();
  bytes_ = 0;
}

void BufferPool::give(Buffer& buffer) {
  if (buffer.capacity == 0) return;
  bytes_ += buffer.capacity;
  buffers_.push_back(std::move(buffer));
  buffer = Buffer{};
  while (bytes_ > limit_ && !buffers_.empty()) {
    bytes_ -= buffers_.front().capacity;
    buffers_.erase(buffers_.begin());
  }
}

void ContextImpl::ensure(Buffer& buffer, std::size_t bytes, std::string_view what) {
  if (bytes <= buffer.capacity && buffer.capacity != 0) return;
  const std::size_t limit = alloc_limit();
  if (bytes > limit) {
    const bool option = limit < limits_.max_alloc;
    throw Error(
        ErrorKind::OutOfMemory,
        "allocating " + format_bytes(bytes) + " for " + std::string(what) + " exceeds " +
            "the largest allocation " + device_name_ + " allows (" + format_bytes(limit) +
            (option ? ", ContextOptions::max_alloc_bytes" : ", CL_DEVICE_MAX_MEM_ALLOC_SIZE") +
            "); use a smaller mesh or a device with more memory",
        option ? "ContextOptions::max_alloc_bytes" : "", std::to_string(bytes),
        std::to_string(limit));
  }
  const std::size_t size = std::max<std::size_t>(bytes, 16);
  pool_->give(buffer);  // the outgrown allocation, for someone else
  if (pool_->take(size, buffer)) return;
  cl_int code = CL_SUCCESS;
  buffer.mem = cl::Buffer(context_, CL_MEM_READ_WRITE, size, nullptr, &code);
  if (code == CL_MEM_OBJECT_ALLOCATION_FAILURE || code == CL_OUT_OF_RESOURCES ||
      code == CL_OUT_OF_HOST_MEMORY) {
    pool_->clear();  // the pooled buffers may be what the device lacks
    buffer.mem = cl::Buffer(context_, CL_MEM_READ_WRITE, size, nullptr, &code);
  }
  check(code, "clCreateBuffer", "allocating " + format_bytes(size) + " for " + std::string(what));
  buffer.capacity = size;
}

void ContextImpl::check_local(cl::Kernel& kernel, std::size_t local) {
  const LaunchLimit& limit = launch_limit(kernel);
  if (local == kRuntimeLocal || local <= limit.max_local) return;
  const std::string name = kernel_name(kernel);
  throw Error(ErrorKind::DeviceLimit,
              "kernel " + name + ": local size " + std::to_string(local) +
                  " exceeds the largest work-group " + name + " runs on " + device_name_ + ", " +
                  std::to_string(limit.max_local) + " (" + limit.reason + ")" +
                  (local_option_.empty() ? std::string(" (an internal error: no option set it)")
                                         : "; lower " + local_option_),
              local_option_, std::to_string(local), std::to_string(limit.max_local));
}

void ContextImpl::launch(cl::Kernel& kernel, std::size_t items, std::size_t local,
                         cl::Event* event) {
  if (items == 0) return;
  if (local == 0) {
    throw Error(ErrorKind::InvalidArgument,
                "kernel " + kernel_name(kernel) + ": a local size of 0 is not allowed" +
                    (local_option_.empty() ? "" : " (" + local_option_ + ")"),
                local_option_, "0", "1");
  }
  const LaunchLimit& limit = launch_limit(kernel);
  if (local == kRuntimeLocal && limit.max_local < limits_.max_work_group) {
    local = std::bit_floor(limit.max_local);  // the runtime might choose a larger group
  }
  check_local(kernel, local);
  {
    cl_int code = CL_SUCCESS;
    const cl_ulong used = kernel.getWorkGroupInfo<CL_KERNEL_LOCAL_MEM_SIZE>(device_, &code);
    check(code, "clGetKernelWorkGroupInfo", "reading the local memory of " + kernel_name(kernel));
    if (used > limits_.local_mem) {
      throw Error(ErrorKind::DeviceLimit,
                  "kernel " + kernel_name(kernel) + " needs " + format_bytes(used) +
                      " of local memory, more than " + device_name_ + " has (" +
                      format_bytes(limits_.local_mem) + ")" +
                      (local_option_.empty() ? "" : "; lower " + local_option_),
                  local_option_, std::to_string(local), std::to_string(limits_.local_mem));
    }
  }
  const bool runtime = local == kRuntimeLocal;
  const std::size_t global = runtime ? items : round_up(items, local);
  cl::Event recorded;
  if (recording_ && event == nullptr) event = &recorded;
  // Without usable timestamps a recorded launch is timed on the host, alone on the queue.
  const bool host_timed = recording_ && !profiling_;
  std::chrono::steady_clock::time_point host_start{};
  if (host_timed) {
    finish("timing kernel " + kernel_name(kernel));
    host_start = std::chrono::steady_clock::now();
  }
  cl_int code =
      queue_.enqueueNDRangeKernel(kernel, cl::NullRange, cl::NDRange(global),
                                  runtime ? cl::NullRange : cl::NDRange(local), nullptr, event);
  if (code != CL_SUCCESS) {
    throw_cl_error(code, "clEnqueueNDRangeKernel",
                   "launching kernel " + kernel_name(kernel) + " (global " +
                       std::to_string(global) + ", local " +
                       (runtime ? std::string("NULL") : std::to_string(local)) + ")");
  }
  if (recording_) {
    double host_ms = 0;
    if (host_timed) {
      finish("timing kernel " + kernel_name(kernel));
      host_ms =
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - host_start)
              .count();
    }
    recorded_.push_back({kernel_name(kernel), runtime ? kRuntimeLocal : local, *event, host_ms});
  }
}

void ContextImpl::write(Buffer& buffer, const void* data, std::size_t bytes,
                        std::string_view what) {
  if (bytes == 0) return;
  check(queue_.enqueueWriteBuffer(buffer.mem, CL_TRUE, 0, bytes, data), "clEnqueueWriteBuffer",
        "uploading " + std::string(what));
}

void ContextImpl::write_async(Buffer& buffer, const void* data, std::size_t bytes,
                              std::string_view what) {
  if (bytes == 0) return;
  check(queue_.enqueueWriteBuffer(buffer.mem, CL_FALSE, 0, bytes, data), "clEnqueueWriteBuffer",
        "uploading " + std::string(what));
}

void ContextImpl::write_whole(Buffer& buffer, std::size_t offset, const void* data,
                              std::size_t bytes, std::string_view what) {
  if (offset == 0 && bytes == buffer.capacity) {
    check(queue_.enqueueWriteBuffer(buffer.mem, CL_TRUE, 0, bytes, data), "clEnqueueWriteBuffer",
          "uploading " + std::string(what));
    return;
  }
  std::vector<unsigned char> whole(buffer.capacity);
  read(buffer, whole.data(), whole.size(), what);
  std::memcpy(&whole[offset], data, bytes);
  check(queue_.enqueueWriteBuffer(buffer.mem, CL_TRUE, 0, whole.size(), whole.data()),
        "clEnqueueWriteBuffer", "uploading " + std::string(what));
}

void ContextImpl::fill(Buffer& buffer, const void* pattern, std::size_t pattern_size,
                       std::size_t offset, std::size_t bytes, std::string_view what) {
  if (bytes == 0) return;
  if (platform_name_ == "Oclgrind") {
    std::vector<unsigned char> data(bytes);
    for (std::size_t i = 0; i + pattern_size <= bytes; i += pattern_size)
      std::memcpy(&data[i], pattern, pattern_size);
    write_whole(buffer, offset, data.data(), bytes, what);
    return;
  }
  check(clEnqueueFillBuffer(queue_(), buffer.mem(), pattern, pattern_size, offset, bytes, 0,
                            nullptr, nullptr),
        "clEnqueueFillBuffer", "filling " + std::string(what));
}

void ContextImpl::read(const Buffer& buffer, void* data, std::size_t bytes, std::string_view what) {
  if (bytes == 0) return;
  check(queue_.enqueueReadBuffer(buffer.mem, CL_TRUE, 0, bytes, data), "clEnqueueReadBuffer",
        "downloading " + std::string(what));
}

void ContextImpl::read_async(const Buffer& buffer, void* data, std::size_t bytes,
                             std::string_view what) {
  if (bytes == 0) return;
  check(queue_.enqueueReadBuffer(buffer.mem, CL_FALSE, 0, bytes, data), "clEnqueueReadBuffer",
        "downloading " + std::string(what));
}

ContextImpl::Mark ContextImpl::marker() {
  Mark mark;
  if (!profiling_) {
    finish("marking a stage boundary");
    mark.host = std::chrono::steady_clock::now();
    return mark;
  }
  check(queue_.enqueueMarkerWithWaitList(nullptr, &mark.event), "clEnqueueMarkerWithWaitList",
        "marking a stage boundary");
  return mark;
}

double ContextImpl::elapsed_ms(const Mark& from_mark, const Mark& to_mark) {
  if (from_mark.event() == nullptr || to_mark.event() == nullptr) {
    return std::chrono::duration<double, std::milli>(to_mark.host - from_mark.host).count();
  }
  const cl::Event& from = from_mark.event;
  const cl::Event& to = to_mark.event;
  cl_ulong start = 0, end = 0;
  check(from.getProfilingInfo(CL_PROFILING_COMMAND_END, &start), "clGetEventProfilingInfo",
        "reading a stage start time");
  check(to.getProfilingInfo(CL_PROFILING_COMMAND_END, &end), "clGetEventProfilingInfo",
        "reading a stage end time");
  return end > start ? static_cast<double>(end - start) * 1e-6 : 0.0;
}

void ContextImpl::finish(std::string_view what) { check(queue_.finish(), "clFinish", what); }

void ContextImpl::set_arg(cl::Kernel& kernel, cl_uint index, const Buffer& buffer) {
  check_arg(kernel, index, kernel.setArg(index, buffer.mem));
}

void ContextImpl::check_arg(cl::Kernel& kernel, cl_uint index, cl_int code) {
  if (code != CL_SUCCESS) {
    throw_cl_error(
        code, "clSetKernelArg",
        "setting argument " + std::to_string(index) + " of kernel " + kernel_name(kernel));
  }
}

std::string kernel_name(const cl::Kernel& kernel) {
  cl_int code = CL_SUCCESS;
  std::string name = kernel.getInfo<CL_KERNEL_FUNCTION_NAME>(&code);
  if (code != CL_SUCCESS) return "<unknown>";
  while (!name.empty() && name.back() == '\0') name.pop_back();
  return name;
}

}  // namespace detail

// --- the public Context ----------------------------------------------------------------------

Context::Context() : Context(ContextOptions{}) {}
Context::Context(const ContextOptions& options)
    : impl_(std::make_unique<detail::ContextImpl>(options)) {}
Context::~Context() = default;
Context::Context(Context&&) noexcept = default;
Context& Context::operator=(Context&&) noexcept = default;

detail::ContextImpl& Context::impl() {
  if (!impl_) throw Error("clbvh::Context: this object was moved from; use the one it moved to");
  return *impl_;
}

const detail::ContextImpl& Context::impl() const { return const_cast<Context*>(this)->impl(); }

std::string Context::device_name() const { return impl().device_name(); }
std::string Context::platform_name() const { return impl().platform_name(); }
DeviceType Context::device_type() const { return impl().type(); }
KernelShape Context::kernel_shape() const { return impl().shape(); }
std::string Context::kernel_shape_reason() const { return impl().shape_reason(); }
std::string Context::selection_reason() const { return impl().selection_reason(); }

std::string Context::describe() const {
  const detail::ContextImpl& ctx = impl();
  const auto& d = ctx.device();
  const auto& l = ctx.limits();
  std::ostringstream out;
  auto text = [&](auto value) {
    std::string s = value;
    while (!s.empty() && s.back() == '\0') s.pop_back();
    return s;
  };
  out << "device:            " << ctx.device_name() << " (" << detail::type_name(ctx.type())
      << ")\n"
      << "platform:          " << ctx.platform_name() << "\n"
      << "chosen because:    " << ctx.selection_reason() << "\n"
      << "OpenCL version:    " << text(d.getInfo<CL_DEVICE_VERSION>()) << "\n"
      << "OpenCL C version:  " << text(d.getInfo<CL_DEVICE_OPENCL_C_VERSION>()) << "\n"
      << "driver version:    " << text(d.getInfo<CL_DRIVER_VERSION>()) << "\n"
      << "compute units:     " << l.compute_units << "\n"
      << "max work-group:    " << l.max_work_group << "\n"
      << "global memory:     " << detail::format_bytes(l.global_mem) << "\n"
      << "max allocation:    " << detail::format_bytes(l.max_alloc) << "\n"
      << "local memory:      " << detail::format_bytes(l.local_mem) << "\n"
      << "exact fp32 divide: "
      << (l.correctly_rounded_divide ? "yes" : "no (the kernels correct each quotient)") << "\n"
      << "fp32 denormals:    "
      << (l.denormals ? "yes" : "no (ray components below 2^-126 are read as +-0)") << "\n"
      << "kernel shape:      " << detail::shape_name(ctx.shape()) << " (" << ctx.shape_reason()
      << ")\n"
      << "loop limit:        "
      << (ctx.loop_limit() == SIZE_MAX
              ? std::string("none found")
              : std::to_string(ctx.loop_limit()) + " iterations per work-group and launch")
      << "\n"
      << "stage times:       "
      << (ctx.profiling() ? "device timestamps (OpenCL profiling)"
                          : "host clock (the device's profiling timestamps are unusable)")
      << "\n"
      << "kernel options:    " << ctx.build_options("") << "\n"
      << "tuned work-groups: ";
  if (ctx.tuning_loaded()) {
    out << ctx.tuning().sizes.size() << " from " << ctx.tuning_path() << "\n";
  } else {
    const std::string& path = ctx.tuning_path();
    out << "none, defaults ("
        << (path.empty() ? "no tuning file" : path + " not found; `clbvh tune` writes it") << ")\n";
  }
  return out.str();
}

std::string describe_platforms() {
  const auto entries = detail::list_devices();
  std::ostringstream out;
  out << "OpenCL devices found:\n";
  for (const auto& e : entries) {
    out << "  [" << e.platform_index << "." << e.device_index << "] " << e.device_name << " ("
        << detail::type_name(e.type) << ") on " << e.platform_name << "\n";
  }
  const std::string selector = detail::selector_from({});
  const auto choice = detail::choose_device(entries, selector, "CLBVH_DEVICE");
  out << "a default Context chooses: " << choice.entry.device_name << " (" << choice.reason
      << ")\n";
  return out.str();
}

std::string_view version() { return CLBVH_VERSION; }

}  // namespace clbvh
