// Dispatch of the radix sort: kernels/build/radix_sort.cl and kernels/build/scan.cl.
#include "host/radix_sort.hpp"

#include <algorithm>
#include <string>
#include <utility>

namespace clbvh::detail {
namespace {

constexpr unsigned kMaxBitsPerPass = 8;
constexpr std::size_t kMaxCount = std::size_t{1} << 31;  // keeps every kernel index in a uint
constexpr std::size_t kCpuChunkAlign = 16;               // keys; a 64-byte line of uint keys
constexpr std::size_t kCpuBlocksPerUnit = 8;             // default chunks per compute unit
// Default chunks hold at least this many keys: a block's fixed cost (clearing and flushing a
// write-combining line per digit, 256 of them) would otherwise outweigh its keys on small
// sorts (6,320 keys: 16 blocks of 400).
constexpr std::size_t kCpuMinChunk = 4096;
constexpr std::size_t kCpuLocal = 1;  // one block per group: groups balance the cores
// A cpu-shaped work-item keeps up to 50 KB of private arrays (write-combining lines), which
// PoCL places on its thread stack once per work-item of a group: 256 x 50 KB overflows the
// default 8 MB stack, 16 x 50 KB does not.
constexpr std::size_t kCpuMaxLocal = 16;
constexpr std::size_t kCpuScanLocal = 64;
// From this many pairs on, the cpu shape splits by the top digit first, where the split and the
// plain passes tie for 32-bit keys (docs/DECISIONS.md). Below it the 256 buckets hold too few
// keys to pay for the extra launches.
constexpr std::size_t kCpuSplitMinCount = std::size_t{1} << 14;
// Below this many pairs, one work-item sorts them all in one launch (radix_sort_cpu_small):
// there the launches of the passes cost more than the keys (docs/DECISIONS.md). The one
// work-item leaves the other cores idle, so the bound stays below where the paths tie.
constexpr std::size_t kCpuSmallBelow = std::size_t{1} << 15;
constexpr std::size_t kGpuLocal = 128;
constexpr std::size_t kGpuPerItem = 4;
constexpr std::size_t kGpuLocalBudget = 32 * 1024;  // bytes per group a default may use
constexpr std::size_t kScanRounds = 16;  // rounds of `local` entries per multi-group segment
constexpr std::size_t kSubBins = 16;     // 2^RADIX_SORT_SUB_BITS

const char* const kFile = "build/radix_sort.cl";
const char* const kScanFile = "build/scan.cl";

// Loop iterations of one cpu-shaped work-item beyond those over its keys: the digit loops of
// a pass (clearing, scanning and flushing 2^8 digits, the flush up to a 16-entry line each).
constexpr std::size_t kCpuDigitLoops = (3 + 16) << kMaxBitsPerPass;

// Whether a work-item that loops `keys_passes` times over keys stays within the device's loop
// limit (ContextImpl::loop_limit; unlimited on most implementations).
bool within_loop_limit(const ContextImpl& ctx, std::size_t keys_passes, unsigned passes) {
  const std::size_t limit = ctx.loop_limit();
  const std::size_t fixed = kCpuDigitLoops * (std::size_t{passes} + 1);
  return limit == SIZE_MAX || (limit > fixed && keys_passes <= limit - fixed);
}

// radix_sort_cpu_choose's answer for the split path, RADIX_SORT_SPLIT in
// kernels/build/radix_sort.cl.
constexpr cl_uint kSplit = 0;

std::size_t kernel_max_local(ContextImpl& ctx, cl::Kernel& kernel) {
  return ctx.launch_limit(kernel).max_local;
}

std::string suffix(unsigned key_bits) { return key_bits == 64 ? "64" : "32"; }

cl::Kernel& key_kernel(ContextImpl& ctx, const char* step, unsigned key_bits) {
  return ctx.kernel(kFile, std::string("radix_sort_") + step + suffix(key_bits));
}

// Local memory of one radix_sort_gpu_scatter group, in bytes.
std::size_t gpu_local_bytes(std::size_t local, std::size_t per_item, unsigned key_bits) {
  const std::size_t tile = local * per_item;
  return 2 * tile * (key_bits / 8 + sizeof(cl_uint)) + kSubBins * local * sizeof(cl_uint) +
         (std::size_t{1} << kMaxBitsPerPass) * sizeof(cl_uint) + local * sizeof(cl_uint);
}

std::string variant_name(SortVariant variant) {
  switch (variant) {
    case SortVariant::Auto:
      return "Auto";
    case SortVariant::Cpu:
      return "Cpu";
    case SortVariant::Gpu:
      return "Gpu";
  }
  return "SortVariant(" + std::to_string(static_cast<int>(variant)) + ")";
}

}  // namespace

SortPlan RadixSorter::plan(ContextImpl& ctx, unsigned key_bits, const SortConfig& config) {
  if (key_bits != 32 && key_bits != 64) {
    throw Error("radix sort: keys have 32 or 64 bits, not " + std::to_string(key_bits));
  }
  if (config.bits_per_pass > kMaxBitsPerPass) {
    throw Error("radix sort: bits_per_pass is 1.." + std::to_string(kMaxBitsPerPass) +
                " (or 0 for the default), not " + std::to_string(config.bits_per_pass));
  }
  SortPlan plan;
  switch (config.variant) {
    case SortVariant::Auto:
      plan.variant = ctx.cpu_shape() ? SortVariant::Cpu : SortVariant::Gpu;
      break;
    case SortVariant::Cpu:
    case SortVariant::Gpu:
      plan.variant = config.variant;
      break;
    default:
      throw Error("radix sort: unknown variant " + variant_name(config.variant));
  }
  const bool cpu = plan.variant == SortVariant::Cpu;
  cl::Kernel& count = key_kernel(ctx, cpu ? "cpu_count" : "gpu_count", key_bits);
  cl::Kernel& scatter = key_kernel(ctx, cpu ? "cpu_scatter" : "gpu_scatter", key_bits);
  std::size_t pass_max = std::min(kernel_max_local(ctx, count), kernel_max_local(ctx, scatter));
  std::size_t scan_max = kernel_max_local(ctx, ctx.kernel(kScanFile, "radix_sort_scan"));
  if (cpu) {
    cl::Kernel& buckets = key_kernel(ctx, "cpu_buckets", key_bits);
    pass_max = std::min(pass_max, kernel_max_local(ctx, buckets));
  } else {
    scan_max =
        std::min({scan_max, kernel_max_local(ctx, ctx.kernel(kScanFile, "radix_sort_scan_reduce")),
                  kernel_max_local(ctx, ctx.kernel(kScanFile, "radix_sort_scan_apply"))});
  }

  if (cpu) {
    plan.bits_per_pass = config.bits_per_pass != 0 ? config.bits_per_pass : 8;
    plan.local = std::min(
        {config.local != 0 ? config.local : ctx.local_size(count, "radix_sort_pass", kCpuLocal),
         pass_max, kCpuMaxLocal});
    plan.local = std::max(plan.local, std::min(ctx.min_loop_group(), pass_max));
    plan.scan_local =
        std::min(config.local != 0 ? config.local
                                   : ctx.local_size(ctx.kernel(kScanFile, "radix_sort_scan"),
                                                    "radix_sort_scan", kCpuScanLocal),
                 scan_max);
    plan.blocks = config.blocks != 0
                      ? config.blocks
                      : kCpuBlocksPerUnit * std::max<std::size_t>(ctx.limits().compute_units, 1);
    plan.default_blocks = config.blocks == 0;
    plan.split_min_count = config.split_min_count != 0 ? config.split_min_count : kCpuSplitMinCount;
    plan.small_below = config.small_below != 0 ? config.small_below : kCpuSmallBelow;
    return plan;
  }

  plan.bits_per_pass = config.bits_per_pass != 0 ? config.bits_per_pass : 4;
  plan.local = std::min(
      config.local != 0 ? config.local : ctx.local_size(count, "radix_sort_pass", kGpuLocal),
      pass_max);
  plan.scan_local = std::min(plan.local, scan_max);
  plan.blocks = config.blocks != 0 ? config.blocks : kGpuPerItem;
  const std::size_t device_local = ctx.limits().local_mem;
  if (config.blocks == 0 && config.local == 0) {
    // Shrink the default tile until it fits the budget a GPU can afford per group.
    const std::size_t budget = std::min(kGpuLocalBudget, device_local);
    while (gpu_local_bytes(plan.local, plan.blocks, key_bits) > budget && plan.blocks > 1) {
      plan.blocks /= 2;
    }
    while (gpu_local_bytes(plan.local, plan.blocks, key_bits) > budget && plan.local > 1) {
      plan.local /= 2;
      plan.scan_local = std::min(plan.scan_local, plan.local);
    }
  }
  const std::size_t need = gpu_local_bytes(plan.local, std::min(plan.blocks, kMaxCount), key_bits);
  if (plan.blocks > kMaxCount || need > device_local) {
    throw Error("radix sort: a Gpu tile of " + std::to_string(plan.local) + " work-items x " +
                std::to_string(plan.blocks) + " keys (" + std::to_string(key_bits) +
                "-bit) needs " + std::to_string(need) + " bytes of local memory; " +
                ctx.device_name() + " has " + std::to_string(device_local));
  }
  return plan;
}

void RadixSorter::sort(ContextImpl& ctx, Buffer& keys, Buffer& values, std::size_t n,
                       unsigned key_bits, unsigned significant_bits, const SortConfig& config) {
  const SortPlan p = plan(ctx, key_bits, config);
  if (significant_bits > key_bits) {
    throw Error("radix sort: " + std::to_string(significant_bits) + " significant bits of " +
                std::to_string(key_bits) + "-bit keys");
  }
  if (n >= kMaxCount) {
    throw Error("radix sort: " + std::to_string(n) + " pairs; at most 2^31 - 1 are supported");
  }
  const std::size_t key_bytes = key_bits / 8;
  if (n > keys.capacity / key_bytes || n > values.capacity / sizeof(cl_uint)) {
    throw Error("radix sort: " + std::to_string(n) + " pairs, but the buffers hold " +
                std::to_string(keys.capacity / key_bytes) + " keys and " +
                std::to_string(values.capacity / sizeof(cl_uint)) + " values");
  }
  if (n <= 1 || significant_bits == 0) return;

  ctx.ensure(scratch_keys_, n * key_bytes, "radix sort scratch keys");
  ctx.ensure(scratch_values_, n * sizeof(cl_uint), "radix sort scratch values");
  Buffer* src_keys = &keys;
  Buffer* src_values = &values;
  if (p.variant == SortVariant::Cpu) {
    sort_cpu(ctx, src_keys, src_values, n, key_bits, significant_bits, p);
  } else {
    sort_gpu(ctx, src_keys, src_values, n, key_bits, significant_bits, p);
  }
  if (src_keys != &keys) {  // an odd number of passes left the result in the scratch buffers
    std::swap(keys, scratch_keys_);
    std::swap(values, scratch_values_);
  }
}

void RadixSorter::sort_cpu(ContextImpl& ctx, Buffer*& keys, Buffer*& values, std::size_t n,
                           unsigned key_bits, unsigned significant_bits, const SortPlan& plan) {
  const unsigned bits = plan.bits_per_pass;
  const unsigned passes = (significant_bits + bits - 1) / bits;
  // The small and split paths sort between the caller's buffers and the scratch ones in their
  // kernels; the result then lies where `passes` plain passes would leave it.
  auto as_plain_passes = [&] {
    if (passes % 2 == 1) {
      keys = &scratch_keys_;
      values = &scratch_values_;
    }
  };
  // Few pairs: one work-item sorts them all in its cache, every pass in one launch, where the
  // launches of the passes would cost more than their keys.
  // (where the device limits a work-item's loops, only while its passes fit under the limit)
  if (n < plan.small_below && within_loop_limit(ctx, n * (std::size_t{passes} + 1), passes)) {
    cl::Kernel& small = key_kernel(ctx, "cpu_small", key_bits);
    ContextImpl::set_args(small, *keys, *values, scratch_keys_, scratch_values_, cl_uint(n),
                          cl_uint(significant_bits), cl_uint(bits));
    ctx.launch(small, 1, 1);
    as_plain_passes();
    return;
  }

  cl::Kernel& count = key_kernel(ctx, "cpu_count", key_bits);
  cl::Kernel& scatter = key_kernel(ctx, "cpu_scatter", key_bits);
  cl::Kernel& scan = ctx.kernel(kScanFile, "radix_sort_scan");
  // Blocks own whole 64-byte lines of keys; every block is non-empty. A default plan keeps
  // blocks of at least kCpuMinChunk keys.
  std::size_t wanted =
      plan.default_blocks ? std::clamp<std::size_t>(n / kCpuMinChunk, 1, plan.blocks) : plan.blocks;
  // Where the device limits a work-item's loops, more blocks keep each chunk under the limit.
  if (ctx.loop_limit() != SIZE_MAX) {
    const std::size_t most =
        ctx.loop_limit() > 2 * kCpuDigitLoops
            ? (ctx.loop_limit() - 2 * kCpuDigitLoops) / kCpuChunkAlign * kCpuChunkAlign
            : kCpuChunkAlign;
    wanted = std::max(wanted, (n + most - 1) / most);
  }
  const std::size_t chunk = round_up((n + wanted - 1) / wanted, kCpuChunkAlign);
  const std::size_t blocks = (n + chunk - 1) / chunk;
  const std::size_t table = (std::size_t{1} << bits) * blocks;
  ctx.ensure(counts_, table * sizeof(cl_uint), "radix sort digit counts");
  ctx.ensure(offsets_, table * sizeof(cl_uint), "radix sort digit offsets");

  // The two halves of one pass over the whole array.
  auto count_and_scan = [&](Buffer& in_keys, unsigned shift, unsigned width) {
    ContextImpl::set_args(count, in_keys, cl_uint(n), cl_uint(chunk), cl_uint(blocks),
                          cl_uint(shift), cl_uint(width), counts_);
    ctx.launch(count, blocks, plan.local);
    ContextImpl::set_args(scan, counts_, offsets_, cl_uint((std::size_t{1} << width) * blocks),
                          cl::Local(plan.scan_local * sizeof(cl_uint)));
    ctx.launch(scan, plan.scan_local, plan.scan_local);
  };
  auto scatter_pass = [&](Buffer& in_keys, Buffer& in_values, Buffer& out_keys, Buffer& out_values,
                          unsigned shift, unsigned width) {
    ContextImpl::set_args(scatter, in_keys, in_values, out_keys, out_values, cl_uint(n),
                          cl_uint(chunk), cl_uint(blocks), cl_uint(shift), cl_uint(width),
                          offsets_);
    ctx.launch(scatter, blocks, plan.local);
  };

  // The split path sorts a bucket of up to n / units keys (radix_sort_cpu_choose falls back to
  // plain passes above that) in one work-item.
  const std::size_t units = std::max<std::uint32_t>(ctx.limits().compute_units, 1);
  if (passes > 1 && n >= plan.split_min_count &&
      within_loop_limit(ctx, (n / units + 1) * passes, passes)) {
    // Split path: count and scan the top digit, let the device choose this path or plain
    // passes from the bucket sizes, then split by the top digit and sort each bucket by the
    // lower digits in cache. The host reads the choice (one round trip) and enqueues only that
    // path's kernels (every launch has a fixed cost, even one that returns at once).
    const unsigned top_shift = significant_bits - bits;
    count_and_scan(*keys, top_shift, bits);
    cl::Kernel& choose = ctx.kernel(kFile, "radix_sort_cpu_choose");
    ctx.ensure(mode_, sizeof(cl_uint), "radix sort mode");
    ContextImpl::set_args(choose, offsets_, cl_uint(blocks), cl_uint(bits), cl_uint(n),
                          cl_uint(units), mode_);
    ctx.launch(choose, 1, 1);
    cl_uint mode = kSplit;
    ctx.read(mode_, &mode, sizeof mode, "radix sort mode");
    if (mode == kSplit) {
      scatter_pass(*keys, *values, scratch_keys_, scratch_values_, top_shift, bits);
      cl::Kernel& buckets = key_kernel(ctx, "cpu_buckets", key_bits);
      ContextImpl::set_args(buckets, scratch_keys_, scratch_values_, *keys, *values, cl_uint(n),
                            offsets_, cl_uint(blocks), cl_uint(bits), cl_uint(top_shift),
                            cl_uint(bits));
      ctx.launch(buckets, std::size_t{1} << bits, plan.local);
      as_plain_passes();
      return;
    }
  }
  // Plain path: LSD passes, lowest digit first.
  Buffer* out_keys = &scratch_keys_;
  Buffer* out_values = &scratch_values_;
  for (unsigned shift = 0; shift < significant_bits; shift += bits) {
    const unsigned width = std::min(bits, significant_bits - shift);
    count_and_scan(*keys, shift, width);
    scatter_pass(*keys, *values, *out_keys, *out_values, shift, width);
    std::swap(keys, out_keys);
    std::swap(values, out_values);
  }
}

void RadixSorter::sort_gpu(ContextImpl& ctx, Buffer*& keys, Buffer*& values, std::size_t n,
                           unsigned key_bits, unsigned significant_bits, const SortPlan& plan) {
  cl::Kernel& count = key_kernel(ctx, "gpu_count", key_bits);
  cl::Kernel& scatter = key_kernel(ctx, "gpu_scatter", key_bits);

  const std::size_t local = plan.local;
  const std::size_t tile = local * plan.blocks;
  const std::size_t groups = (n + tile - 1) / tile;
  const std::size_t table = (std::size_t{1} << plan.bits_per_pass) * groups;
  if (table > 0xFFFFFFFFu) {
    throw Error("radix sort: " + std::to_string(groups) + " tiles of " + std::to_string(tile) +
                " keys make a digit table too large; use larger tiles");
  }
  ctx.ensure(counts_, table * sizeof(cl_uint), "radix sort digit counts");
  ctx.ensure(offsets_, table * sizeof(cl_uint), "radix sort digit offsets");

  Buffer* out_keys = &scratch_keys_;
  Buffer* out_values = &scratch_values_;
  const std::size_t key_bytes = key_bits / 8;
  for (unsigned shift = 0; shift < significant_bits; shift += plan.bits_per_pass) {
    const unsigned width = std::min(plan.bits_per_pass, significant_bits - shift);
    const std::size_t digits = std::size_t{1} << width;
    ContextImpl::set_args(count, *keys, cl_uint(n), cl_uint(plan.blocks), cl_uint(shift),
                          cl_uint(width), counts_, cl::Local(digits * sizeof(cl_uint)));
    ctx.launch(count, groups * local, local);
    scan_table(ctx, digits * groups, plan.scan_local);
    ContextImpl::set_args(scatter, *keys, *values, *out_keys, *out_values, cl_uint(n),
                          cl_uint(plan.blocks), cl_uint(shift), cl_uint(width), counts_, offsets_,
                          cl::Local(2 * tile * key_bytes), cl::Local(2 * tile * sizeof(cl_uint)),
                          cl::Local(std::min(kSubBins, digits) * local * sizeof(cl_uint)),
                          cl::Local(digits * sizeof(cl_uint)), cl::Local(local * sizeof(cl_uint)));
    ctx.launch(scatter, groups * local, local);
    std::swap(keys, out_keys);
    std::swap(values, out_values);
  }
}

void RadixSorter::scan_table(ContextImpl& ctx, std::size_t count, std::size_t local) {
  scan_uints(ctx, counts_, offsets_, count, local, {partials_, partial_offsets_});
}

void scan_uints(ContextImpl& ctx, const Buffer& in, Buffer& out, std::size_t count,
                std::size_t local, const ScanScratch& scratch) {
  cl::Kernel& scan = ctx.kernel(kScanFile, "radix_sort_scan");
  const std::size_t segment = local * kScanRounds;
  if (count <= segment) {  // one group scans it all
    ContextImpl::set_args(scan, in, out, cl_uint(count), cl::Local(local * sizeof(cl_uint)));
    ctx.launch(scan, local, local);
    return;
  }
  // Reduce segments, scan their sums in one group, then scan each segment from its base.
  cl::Kernel& reduce = ctx.kernel(kScanFile, "radix_sort_scan_reduce");
  cl::Kernel& apply = ctx.kernel(kScanFile, "radix_sort_scan_apply");
  const std::size_t segments = (count + segment - 1) / segment;
  ctx.ensure(scratch.partials, segments * sizeof(cl_uint), "scan partials");
  ctx.ensure(scratch.partial_offsets, segments * sizeof(cl_uint), "scan partials");
  ContextImpl::set_args(reduce, in, cl_uint(count), cl_uint(segment), scratch.partials,
                        cl::Local(local * sizeof(cl_uint)));
  ctx.launch(reduce, segments * local, local);
  ContextImpl::set_args(scan, scratch.partials, scratch.partial_offsets, cl_uint(segments),
                        cl::Local(local * sizeof(cl_uint)));
  ctx.launch(scan, local, local);
  ContextImpl::set_args(apply, in, out, cl_uint(count), cl_uint(segment), scratch.partial_offsets,
                        cl::Local(local * sizeof(cl_uint)));
  ctx.launch(apply, segments * local, local);
}

}  // namespace clbvh::detail
