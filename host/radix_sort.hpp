// The device radix sort every builder shares: a stable LSD sort of (key, value) pairs, keys
// uint or ulong, values uint, on the context's in-order queue. Kernels:
// kernels/build/radix_sort.cl, kernels/build/scan.cl.
#pragma once

#include <cstddef>

#include "host/context_impl.hpp"

namespace clbvh::detail {

/// The shape of the sort. Cpu: a few work-items, each owning one long contiguous chunk with a
/// private histogram (below small_below pairs one work-item sorts them all in one launch);
/// from split_min_count pairs on it first splits by the top digit and then sorts each bucket
/// in cache. Gpu: many work-groups over small tiles ranked in local memory (slower than Cpu on
/// PoCL; `clbvh bench sort` compares both with std::stable_sort). Auto: Cpu on CPU devices, Gpu
/// on every other device. Both are correct everywhere.
enum class SortVariant { Auto, Cpu, Gpu };

/// Tuning of RadixSorter::sort. Every 0 means the variant's default for the device.
struct SortConfig {
  SortVariant variant = SortVariant::Auto;
  /// Digit width in bits, 1..8 (0: 8 for Cpu, 4 for Gpu). Passes = ceil(significant_bits /
  /// bits_per_pass); the last pass only takes the bits that are left.
  unsigned bits_per_pass = 0;
  /// Work-group size of every kernel of the sort, clamped to each kernel's
  /// CL_KERNEL_WORK_GROUP_SIZE (0: Cpu 1, and 64 for its table scan; Gpu 128). Cpu: at most
  /// 16 (larger requests are clamped: each work-item keeps ~50 KB of private arrays); a group
  /// of `local` blocks runs on one core, so keep blocks / local >= cores.
  std::size_t local = 0;
  /// Cpu: the number of contiguous chunks (work-items) per pass, at most one per 16 keys
  /// (0: 8 per compute unit). Gpu: keys per work-item, so a tile holds local * blocks keys
  /// (0: 4); the tile must fit the device's local memory.
  std::size_t blocks = 0;
  /// Cpu: from this many pairs on, split by the top digit first and finish each bucket in
  /// cache, when no bucket holds more than a core's share (0: 2^14 for 32- and 64-bit keys;
  /// 1: always; SIZE_MAX: never). Gpu: unused.
  std::size_t split_min_count = 0;
  /// Cpu: below this many pairs one work-item sorts them all, every pass in one launch (0: the
  /// default, kCpuSmallBelow in host/radix_sort.cpp; 1: never; SIZE_MAX: always). Gpu: unused.
  std::size_t small_below = 0;
};

/// A SortConfig with every default filled in and every size clamped, as sort() runs it.
struct SortPlan {
  SortVariant variant = SortVariant::Cpu;  // never Auto
  unsigned bits_per_pass = 0;
  std::size_t local = 0;            // count, scatter (and Cpu bucket) kernels
  std::size_t scan_local = 0;       // the table scans
  std::size_t blocks = 0;           // Cpu: chunks requested; Gpu: keys per work-item
  bool default_blocks = false;      // Cpu: blocks is the default (fewer for small sorts)
  std::size_t split_min_count = 0;  // Cpu: smallest n for the top-digit split
  std::size_t small_below = 0;      // Cpu: below this n, one work-item sorts all
};

/// The scratch of scan_uints beyond its input and output: the segment sums of a table too big
/// for one work-group, and their exclusive scan.
struct ScanScratch {
  Buffer& partials;
  Buffer& partial_offsets;
};

/// Enqueues the exclusive prefix sum of the uints in[0, count) into out[0, count) (`out` may
/// not be `in`): one work-group of `local` items (kernels/build/scan.cl, radix_sort_scan) up to
/// 16 `local` entries, else segment sums, their scan, and each segment from its base (three
/// kernels). `local` must fit all three kernels. Deterministic: the same sums whatever `local`.
/// The radix sort's table scan; the wide collapse numbers each level's nodes with it.
void scan_uints(ContextImpl& ctx, const Buffer& in, Buffer& out, std::size_t count,
                std::size_t local, const ScanScratch& scratch);

/// Sorts pairs on the device and keeps its scratch buffers between calls (they only grow), so
/// repeated sorts of similar sizes allocate nothing. Not thread-safe, like its ContextImpl.
class RadixSorter {
 public:
  /// Sorts the first n pairs of keys / values stably by the low `significant_bits` bits of the
  /// key (keys are uint when key_bits == 32, ulong when 64; values are uint; higher key bits
  /// are ignored for ordering and kept in the output). The result ends in `keys` / `values`:
  /// after an odd number of passes these Buffer objects are swapped with the sorter's scratch,
  /// so other copies of the old cl::Buffer handles no longer hold the result. Only enqueues
  /// (3 kernels per pass, plus 3 for the Cpu split, whose path the device picks itself; 3 to 5
  /// per pass on Gpu; no host round trip) and returns before the work completes. Reading the
  /// result needs a finish or a blocking read on ctx.queue(). Costs 2 extra pair buffers of
  /// device memory (kept for the next call) and tables of 2^bits_per_pass x blocks uints.
  /// n = 0 and significant_bits = 0 do nothing. Throws Error before enqueuing anything
  /// when key_bits is not 32 or 64, significant_bits > key_bits, bits_per_pass > 8, n >= 2^31,
  /// a buffer holds fewer than n elements, or a Gpu tile does not fit local memory.
  void sort(ContextImpl& ctx, Buffer& keys, Buffer& values, std::size_t n, unsigned key_bits,
            unsigned significant_bits, const SortConfig& config = {});

  /// The plan sort() follows for this device and config; throws Error as sort() does for a bad
  /// config or key_bits.
  static SortPlan plan(ContextImpl& ctx, unsigned key_bits, const SortConfig& config = {});

 private:
  void sort_cpu(ContextImpl& ctx, Buffer*& keys, Buffer*& values, std::size_t n, unsigned key_bits,
                unsigned significant_bits, const SortPlan& plan);
  void sort_gpu(ContextImpl& ctx, Buffer*& keys, Buffer*& values, std::size_t n, unsigned key_bits,
                unsigned significant_bits, const SortPlan& plan);
  void scan_table(ContextImpl& ctx, std::size_t count, std::size_t local);

  Buffer scratch_keys_;
  Buffer scratch_values_;
  Buffer counts_;    // [digit][block] digit counts of one pass
  Buffer offsets_;   // their exclusive scan: first output position of each (digit, block)
  Buffer partials_;  // segment sums of a multi-group scan
  Buffer partial_offsets_;
  Buffer mode_;  // Cpu split: the path the device chose (one uint)
};

}  // namespace clbvh::detail
