// The device radix sort every builder shares: a stable LSD sort of (key, value) pairs, keys
// uint or ulong, values uint, on the context's in-order queue. Kernels: kernels/radix_sort.cl.
#pragma once

#include <cstddef>

#include "host/context_impl.hpp"

namespace clbvh::detail {

/// The shape of the sort. Cpu: a few work-items, each sorting one long contiguous chunk (fast
/// on PoCL, about 7x std::sort there). Gpu: many work-groups over small tiles ranked in local
/// memory. Auto: Cpu on CPU devices, Gpu on every other device. Both are correct everywhere.
enum class SortVariant { Auto, Cpu, Gpu };

/// Tuning of RadixSorter::sort. Every 0 means the variant's default for the device.
struct SortConfig {
  SortVariant variant = SortVariant::Auto;
  /// Digit width in bits, 1..8 (0: 8 for Cpu, 4 for Gpu). Passes = ceil(significant_bits /
  /// bits_per_pass); the last pass only takes the bits that are left.
  unsigned bits_per_pass = 0;
  /// Work-group size of every kernel of the sort, clamped to each kernel's
  /// CL_KERNEL_WORK_GROUP_SIZE (0: Cpu 1 for count/scatter and 64 for the scan, Gpu 128).
  /// Cpu: groups of `local` blocks run on one core each, so keep blocks / local >= cores.
  std::size_t local = 0;
  /// Cpu: the number of contiguous chunks (work-items) per pass, at most one per 16 keys
  /// (0: 8 per compute unit). Gpu: keys per work-item, so a tile holds local * blocks keys
  /// (0: 4); the tile must fit the device's local memory.
  std::size_t blocks = 0;
};

/// A SortConfig with every default filled in and every size clamped, as sort() runs it.
struct SortPlan {
  SortVariant variant = SortVariant::Cpu;  // never Auto
  unsigned bits_per_pass = 0;
  std::size_t local = 0;       // count and scatter kernels
  std::size_t scan_local = 0;  // the table scans
  std::size_t blocks = 0;      // Cpu: chunks requested; Gpu: keys per work-item
};

/// Sorts pairs on the device and keeps its scratch buffers between calls (they only grow), so
/// repeated sorts of similar sizes allocate nothing. Not thread-safe, like its ContextImpl.
class RadixSorter {
 public:
  /// Sorts the first n pairs of keys / values stably by the low `significant_bits` bits of the
  /// key (keys are uint when key_bits == 32, ulong when 64; values are uint; higher key bits
  /// are ignored for ordering and kept in the output). The result ends in `keys` / `values`:
  /// after an odd number of passes these Buffer objects are swapped with the sorter's scratch,
  /// so other copies of the old cl::Buffer handles no longer hold the result. Only enqueues
  /// (3 kernels per pass on Cpu, 3 to 5 on Gpu; no host round trip) and returns before the work
  /// completes. n = 0 and significant_bits = 0 do nothing. Throws Error before enqueuing anything
  /// when key_bits is not 32 or 64, significant_bits > key_bits, bits_per_pass > 8, n >= 2^31,
  /// a buffer holds fewer than n elements, or a Gpu tile does not fit local memory.
  void sort(ContextImpl& ctx, Buffer& keys, Buffer& values, std::size_t n, unsigned key_bits,
            unsigned significant_bits, const SortConfig& config = {});

  /// The plan sort() follows for this device and config; throws Error as sort() does for a bad
  /// config or key_bits.
  static SortPlan plan(ContextImpl& ctx, unsigned key_bits, const SortConfig& config = {});

 private:
  void sort_cpu(ContextImpl& ctx, Buffer*& keys, Buffer*& values, std::size_t n,
                unsigned key_bits, unsigned significant_bits, const SortPlan& plan);
  void sort_gpu(ContextImpl& ctx, Buffer*& keys, Buffer*& values, std::size_t n,
                unsigned key_bits, unsigned significant_bits, const SortPlan& plan);
  void scan_table(ContextImpl& ctx, std::size_t count, std::size_t local);

  Buffer scratch_keys_;
  Buffer scratch_values_;
  Buffer counts_;       // [digit][block] digit counts of one pass
  Buffer offsets_;      // their exclusive scan: first output position of each (digit, block)
  Buffer partials_;     // segment sums of a multi-group scan
  Buffer partial_offsets_;
};

}  // namespace clbvh::detail
