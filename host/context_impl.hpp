// The OpenCL state behind clbvh::Context: device, queue, compiled programs, the buffer pool,
// per-context services (the stages' Workspace, lib/workspace.hpp), and the one launch path every
// kernel goes through. Algorithms in lib/ use this narrow interface and never create queues or
// programs themselves.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <typeindex>
#include <utility>
#include <vector>

#include "clbvh/clbvh.hpp"
#include "host/cl.hpp"
#include "host/tuning.hpp"

namespace clbvh::detail {

/// A device buffer that keeps its allocation across uses: ensure() only reallocates when the
/// request outgrows it (first-touch allocation is slow on the CPU devices we test on). A move
/// leaves the source empty (capacity 0), so that a moved-from buffer is never pooled.
struct Buffer {
  cl::Buffer mem;
  std::size_t capacity = 0;  // bytes

  Buffer() = default;
  Buffer(const Buffer&) = default;
  Buffer& operator=(const Buffer&) = default;
  Buffer(Buffer&& other) noexcept
      : mem(std::move(other.mem)), capacity(std::exchange(other.capacity, 0)) {}
  Buffer& operator=(Buffer&& other) noexcept {
    mem = std::move(other.mem);
    capacity = std::exchange(other.capacity, 0);
    return *this;
  }
};

/// Device buffers released by destroyed BVHs (and outgrown scratch buffers), kept for the next
/// allocation of the same size: rebuilding a mesh of the same size (a frame of an animation,
/// a benchmark's repeated build) then reuses memory the device has already touched instead of
/// paying first-touch page faults (on CPU devices the kernel maps fresh pages on first write,
/// a cost of the order of the build itself for a large mesh). Only exact sizes are reused,
/// so Bvh::Stats::bytes never counts a larger recycled allocation. Shared by the context and
/// the BVHs built on it (a BVH may outlive its context); not thread-safe, like Context.
class BufferPool {
 public:
  explicit BufferPool(std::size_t limit_bytes) : limit_(limit_bytes) {}

  /// A pooled buffer of exactly `bytes`, removed from the pool; false when there is none.
  bool take(std::size_t bytes, Buffer& out);

  /// Keeps `buffer` (emptied) for a later take(), dropping the oldest buffers beyond the
  /// pool's byte limit.
  void give(Buffer& buffer);

  /// Frees every pooled buffer.
  void clear();

  std::size_t bytes() const { return bytes_; }

 private:
  std::size_t limit_;
  std::size_t bytes_ = 0;
  std::vector<Buffer> buffers_;  // oldest first
};

/// The limits of the chosen device that the library consults.
struct DeviceLimits {
  std::size_t max_alloc = 0;              // CL_DEVICE_MAX_MEM_ALLOC_SIZE, bytes
  std::size_t global_mem = 0;             // CL_DEVICE_GLOBAL_MEM_SIZE, bytes
  std::size_t local_mem = 0;              // CL_DEVICE_LOCAL_MEM_SIZE, bytes
  std::size_t max_work_group = 0;         // CL_DEVICE_MAX_WORK_GROUP_SIZE
  std::uint32_t compute_units = 0;        // CL_DEVICE_MAX_COMPUTE_UNITS
  bool correctly_rounded_divide = false;  // CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT
  bool denormals = false;                 // CL_FP_DENORM (single precision)
};

class ContextImpl {
 public:
  explicit ContextImpl(const ContextOptions& options);

  const cl::Device& device() const { return device_; }
  const cl::Context& context() const { return context_; }
  cl::CommandQueue& queue() { return queue_; }
  DeviceType type() const { return type_; }
  /// The kernel shape (never Auto), resolved once at construction; every host default that
  /// differs between the shapes asks cpu_shape(), and the kernels see it as CLBVH_GPU.
  KernelShape shape() const { return shape_; }
  bool cpu_shape() const { return shape_ == KernelShape::Cpu; }
  const std::string& shape_reason() const { return shape_reason_; }
  /// The most loop iterations one work-group may run in one launch before the implementation
  /// cuts its loops short without an error (Mesa llvmpipe: 65535, all loops of the kernel and
  /// all items of the group together, tests/data/mesa_loop_limit.cl); SIZE_MAX where no such
  /// limit was found. Host code that gives a work-item a long serial run (the Cpu shape) keeps
  /// each group's runs under it.
  std::size_t loop_limit() const { return loop_limit_; }
  /// The narrowest work-group a kernel with long per-item loops may be launched with: 1, or
  /// where loops are limited (Mesa llvmpipe) 16. llvmpipe runs a work-group's items as the
  /// lanes of one SIMD loop nest and counts the limit per group, and groups narrower than its
  /// SIMD width had loops cut short far below the limit (radix_sort_cpu_buckets in groups of
  /// one: the last seven of 256 buckets left half sorted; groups of 8 or more were right).
  std::size_t min_loop_group() const { return loop_limit_ == SIZE_MAX ? 1 : 16; }
  const DeviceLimits& limits() const { return limits_; }
  const std::string& device_name() const { return device_name_; }
  const std::string& platform_name() const { return platform_name_; }
  const std::string& selection_reason() const { return reason_; }

  /// The kernel `name` of kernels/<file>, built with `defines` (e.g. "-DKEY_BITS=64") on top of
  /// the library's fixed options. Programs are built once per (file, defines) and cached; a
  /// build failure throws Error with the device's build log.
  cl::Kernel& kernel(std::string_view file, std::string_view name, std::string_view defines = {});

  /// The full option string used to build a program with `defines`.
  std::string build_options(std::string_view defines) const;

  /// Makes `buffer` hold at least `bytes` (at least 1 byte is allocated), reallocating only
  /// when it is too small: the outgrown buffer goes to pool(), and a pooled buffer of the
  /// exact size is taken before a new one is allocated. Throws Error naming `what` if `bytes`
  /// exceeds the allocation limit.
  void ensure(Buffer& buffer, std::size_t bytes, std::string_view what);

  /// The pool of released buffers that ensure() draws from; BVHs give theirs back to it.
  const std::shared_ptr<BufferPool>& pool() const { return pool_; }

  /// The largest allocation this context accepts: the device limit, lowered by
  /// ContextOptions::max_alloc_bytes.
  std::size_t alloc_limit() const;

  /// The largest work-group `kernel` can run on this device, and why: the least of
  /// CL_KERNEL_WORK_GROUP_SIZE, CL_DEVICE_MAX_WORK_GROUP_SIZE and, on PoCL's CPU device, the
  /// worker thread's stack over the kernel's private bytes per work-item (pocl_private_bytes
  /// in host/context.cpp). Computed once per kernel object.
  struct LaunchLimit {
    std::size_t max_local = 0;  // >= 1
    std::string reason;         // what sets it, for messages
  };
  const LaunchLimit& launch_limit(cl::Kernel& kernel);
  /// The least launch_limit over the kernels created so far whose name starts with one of
  /// `prefixes` (the variants a workload built, for the work-group sweep); max_local is 0
  /// where none matches.
  LaunchLimit least_launch_limit(const std::vector<std::string>& prefixes);

  /// An automatic size (a call site's default, a tuned size) lowered to what `kernel` runs:
  /// `wanted` where it fits, else the largest power of two within launch_limit (a multiple of
  /// CL_KERNEL_PREFERRED_WORK_GROUP_SIZE_MULTIPLE where that is a power of two below it).
  std::size_t fit_local(cl::Kernel& kernel, std::size_t wanted);
  /// The size check of launch(), for call sites that launch narrower groups than the size
  /// asked (oibvh_build's top levels) and still owe the caller the check of the size asked: an
  /// explicit `local` above launch_limit is the same Error launch() gives.
  void check_local(cl::Kernel& kernel, std::size_t local);

  /// Enqueues `kernel` over `items` work-items in groups of `local` (the global size is rounded
  /// up to a multiple of `local`; kernels bounds-check against the real count themselves);
  /// local == kRuntimeLocal passes a NULL local size (global = items, the runtime chooses),
  /// except where the runtime could choose a group the kernel cannot run (launch_limit below
  /// the device's maximum): then the largest power of two within the limit. items == 0
  /// enqueues nothing. A local size above launch_limit, or a kernel needing more local memory
  /// than the device has, is an Error of kind DeviceLimit naming the kernel, the size and the
  /// limit, and the option that asked for the size while an ExplicitLocal is alive: nothing is
  /// enqueued. Other failures name the kernel.
  void launch(cl::Kernel& kernel, std::size_t items, std::size_t local, cl::Event* event = nullptr);

  /// The option a caller's explicit local size came from ("BuildOptions::local_size"), named
  /// by launch's errors while set; empty when none. Set through ExplicitLocal.
  const std::string& local_option() const { return local_option_; }

  /// The work-group size to launch `kernel` with: the tuned size of `key` (a kernel name, or a
  /// group of kernels that must share one size, e.g. "radix_sort_pass"), else `fallback` (the
  /// call site's default), either lowered to what the kernel runs (fit_local). A tuned `null`
  /// gives kRuntimeLocal where `runtime_ok` (the kernel's local memory does not depend on the
  /// size), else the fallback. Call sites ask only when the caller gave no explicit size.
  std::size_t local_size(cl::Kernel& kernel, std::string_view key, std::size_t fallback,
                         bool runtime_ok = false);
  /// The table behind local_size(): loaded from tuning_path() at start; set_local_size and
  /// clear_local_sizes change it for this context only (the work-group sweep).
  const TuningTable& tuning() const { return tuning_; }
  void set_local_size(std::string_view key, std::size_t size);
  void erase_local_size(std::string_view key) {
    if (auto it = tuning_.sizes.find(key); it != tuning_.sizes.end()) tuning_.sizes.erase(it);
  }
  void clear_local_sizes() { tuning_.sizes.clear(); }
  /// The tuning file consulted at start ("" when none), and whether it existed.
  const std::string& tuning_path() const { return tuning_path_; }
  bool tuning_loaded() const { return tuning_loaded_; }

  /// Kernel timing for the work-group sweep: while on, every launch records a profiling
  /// event; kernel_times() finishes the queue and returns the device time (ms) per kernel
  /// name since the last call, then forgets it.
  struct KernelTime {
    double ms = 0;  // device time summed over the launches (wall time where !profiling())
    std::size_t launches = 0;
    std::size_t local = 0;  // local size of the last launch (kRuntimeLocal: NULL)
  };

  void record_kernel_times(bool on) { recording_ = on; }
  std::map<std::string, KernelTime> kernel_times();

  /// Blocking copies between host memory and a buffer; `what` names the data in errors.
  void write(Buffer& buffer, const void* data, std::size_t bytes, std::string_view what);
  /// A copy into a buffer that only enqueues: `data` must stay valid and unchanged until the
  /// queue has run it (a later blocking read or finish()).
  void write_async(Buffer& buffer, const void* data, std::size_t bytes, std::string_view what);
  void read(const Buffer& buffer, void* data, std::size_t bytes, std::string_view what);
  /// Enqueues filling `bytes` bytes from `offset` with copies of the `pattern_size`-byte
  /// pattern (clEnqueueFillBuffer). On Oclgrind a blocking write instead (write_whole): its
  /// uninitialised-value checker (21.10) treats memory filled by clEnqueueFillBuffer as never
  /// written (tests/repro/README.md).
  void fill(Buffer& buffer, const void* pattern, std::size_t pattern_size, std::size_t offset,
            std::size_t bytes, std::string_view what);
  /// The same for a 32-bit pattern over the first `bytes` bytes.
  void fill(Buffer& buffer, cl_uint pattern, std::size_t bytes, std::string_view what) {
    fill(buffer, &pattern, sizeof pattern, 0, bytes, what);
  }
  /// A copy out of a buffer that only enqueues: `data` is filled once the queue has run it
  /// (a later blocking read or finish()), and must outlive that.
  void read_async(const Buffer& buffer, void* data, std::size_t bytes, std::string_view what);

  template <class T>
  void upload(Buffer& buffer, std::span<const T> data, std::string_view what) {
    ensure(buffer, data.size_bytes(), what);
    write(buffer, data.data(), data.size_bytes(), what);
  }
  /// upload() through write_async: `data` must outlive the copy.
  template <class T>
  void upload_async(Buffer& buffer, std::span<const T> data, std::string_view what) {
    ensure(buffer, data.size_bytes(), what);
    write_async(buffer, data.data(), data.size_bytes(), what);
  }
  template <class T>
  std::vector<T> download(const Buffer& buffer, std::size_t count, std::string_view what) {
    std::vector<T> out(count);
    read(buffer, out.data(), count * sizeof(T), what);
    return out;
  }

  /// A stage boundary: a marker on the queue, the device time between two markers
  /// (CL_PROFILING_COMMAND_END of each) being the time of the commands between them, read after
  /// the queue has finished. Where the device's timestamps are unusable (profiling() false) the
  /// queue is finished and the host clock read instead: wall time, with a wait per boundary.
  struct Mark {
    cl::Event event;  // null when the host clock was read
    std::chrono::steady_clock::time_point host{};
  };
  Mark marker();
  static double elapsed_ms(const Mark& from, const Mark& to);
  /// Whether CL_PROFILING_COMMAND_START/END give device times (not on Mesa 22.3's Rusticl).
  bool profiling() const { return profiling_; }

  /// Waits for everything enqueued so far.
  void finish(std::string_view what);

  /// One default-constructed T per context: the stages' scratch (Workspace, lib/workspace.hpp)
  /// and settings such as HlbvhLaunch.
  template <class T>
  T& service() {
    auto& slot = services_[std::type_index(typeid(T))];
    if (!slot) slot = std::make_shared<T>();
    return *static_cast<T*>(slot.get());
  }

  /// Sets the arguments of `kernel` in order; each failure names the kernel and the index.
  template <class... Args>
  static void set_args(cl::Kernel& kernel, const Args&... args) {
    cl_uint index = 0;
    (set_arg(kernel, index++, args), ...);
  }

 private:
  void resolve_shape(KernelShape requested);
  static void set_arg(cl::Kernel& kernel, cl_uint index, const Buffer& buffer);
  template <class T>
  static void set_arg(cl::Kernel& kernel, cl_uint index, const T& value) {
    check_arg(kernel, index, kernel.setArg(index, value));
  }
  static void check_arg(cl::Kernel& kernel, cl_uint index, cl_int code);

  cl::Program& program(std::string_view file, std::string_view defines);
  /// Oclgrind: `bytes` bytes of `data` at `offset` by a blocking write of the whole buffer, the
  /// bytes outside them read back first. Its uninitialised-value checker (21.10) knows, after a
  /// host write, only the write's length from offset 0 as written (tests/repro/README.md). Not
  /// used by write(): an upload from offset 0 then leaves the bytes past it unwritten to the
  /// checker, so that a kernel reading past an upload is still reported.
  void write_whole(Buffer& buffer, std::size_t offset, const void* data, std::size_t bytes,
                   std::string_view what);

  friend class ExplicitLocal;
  std::string local_option_;
  bool pocl_cpu_ = false;                           // PoCL's CPU device (pthread or basic driver)
  std::map<cl_kernel, std::size_t> private_bytes_;  // per work-item on PoCL's CPU device
  std::map<cl_kernel, LaunchLimit> launch_limits_;

  cl::Platform platform_;
  cl::Device device_;
  cl::Context context_;
  cl::CommandQueue queue_;
  DeviceType type_ = DeviceType::Other;
  KernelShape shape_ = KernelShape::Cpu;
  std::string shape_reason_;
  std::size_t loop_limit_ = SIZE_MAX;
  bool profiling_ = true;
  DeviceLimits limits_;
  std::string device_name_;
  std::string platform_name_;
  std::string reason_;
  ContextOptions options_;
  std::map<std::string, cl::Program, std::less<>> programs_;  // key: file + '\n' + defines
  std::map<std::string, cl::Kernel, std::less<>> kernels_;    // key: program key + '\n' + name
  std::map<std::type_index, std::shared_ptr<void>> services_;
  std::shared_ptr<BufferPool> pool_;
  TuningTable tuning_;
  std::string tuning_path_;
  bool tuning_loaded_ = false;
  bool recording_ = false;
  struct Recorded {
    std::string name;
    std::size_t local;
    cl::Event event;
    double host_ms;  // the launch's wall time where profiling_ is false
  };
  std::vector<Recorded> recorded_;
};

/// An explicit work-group size (`size` != 0) above CL_DEVICE_MAX_WORK_GROUP_SIZE is an Error
/// of kind DeviceLimit from `call` naming `option` ("BuildOptions::local_size"), the size and
/// the limit: no kernel of the device runs it (and SIZE_MAX would read as kRuntimeLocal).
void check_explicit_local(const ContextImpl& ctx, std::size_t size, std::string_view call,
                          std::string_view option);

/// Names `option` (e.g. "BuildOptions::local_size") in the launch errors of `ctx` while alive,
/// where the caller gave an explicit size (`size` != 0); restores the previous name after.
class ExplicitLocal {
 public:
  ExplicitLocal(ContextImpl& ctx, std::string_view option, std::size_t size)
      : ctx_(ctx), saved_(ctx.local_option_) {
    if (size != 0) ctx.local_option_ = std::string(option);
  }
  ExplicitLocal(const ExplicitLocal&) = delete;
  ExplicitLocal& operator=(const ExplicitLocal&) = delete;
  ~ExplicitLocal() { ctx_.local_option_ = std::move(saved_); }

 private:
  ContextImpl& ctx_;
  std::string saved_;
};

/// Waits for the context's queue when its scope is left by an exception, so that no copy
/// enqueued by write_async still reads host memory that the unwinding frees.
class DrainOnUnwind {
 public:
  explicit DrainOnUnwind(ContextImpl& ctx) : ctx_(ctx), exceptions_(std::uncaught_exceptions()) {}
  DrainOnUnwind(const DrainOnUnwind&) = delete;
  DrainOnUnwind& operator=(const DrainOnUnwind&) = delete;
  ~DrainOnUnwind() {
    if (std::uncaught_exceptions() > exceptions_) ctx_.queue().finish();  // errors: nothing to add
  }

 private:
  ContextImpl& ctx_;
  int exceptions_;
};

/// The name of a kernel object, for messages.
std::string kernel_name(const cl::Kernel& kernel);

/// Rounds n up to a multiple of m (m > 0).
constexpr std::size_t round_up(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

}  // namespace clbvh::detail
