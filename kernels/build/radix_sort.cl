// Stable LSD radix sort of (key, value) pairs: uint or ulong keys, uint values, 1 to 8 bits per
// pass. Each pass counts digits per block into a [digit][block] table, scans the table
// (digit-major, so the scan gives every (digit, block) its first output position), then
// scatters every block in its input order, which keeps the sort stable. This is the classic
// portable count / scan / scatter sort (Zagha & Blelloch 1991, "Radix sort for vector
// multiprocessors", Supercomputing '91). Nothing here waits on another work-group:
// passes synchronise between kernel launches.
//
// Two shapes (host/radix_sort.cpp picks one):
//   cpu: a few work-items, each owning one long contiguous chunk with a private histogram.
//        PoCL runs the work-items of a group one after another on one thread, so this streams
//        through memory like a host radix sort on each core. It first splits the keys by their
//        top digit, then finishes each bucket in cache (see "The cpu shape" below).
//   gpu: one work-group per tile of local size x per_item keys; the tile is ranked stably in
//        local memory (no atomics in the ranking), so writes leave in runs of equal digits.
// The kernels that touch keys exist for 32-bit and 64-bit keys (suffix 32 / 64), stamped out by
// RADIX_SORT_KEY_KERNELS below, so a sort never needs its own build options.

#define RADIX_SORT_MAX_DIGITS 256  // 2^8 bins: 8 bits per pass at most
#define RADIX_SORT_SUB_BITS 4      // the gpu tile ranking splits a digit into 4-bit steps
#define RADIX_SORT_LINE 16         // entries per write-combining line (64 bytes of uint)

// The path of the cpu shape that radix_sort_cpu_choose picks (mode[0], read by the host).
#define RADIX_SORT_SPLIT 0u
#define RADIX_SORT_PLAIN 1u

// A store of a whole aligned line that bypasses the cache where the compiler has the builtin
// (clang, so PoCL); elsewhere a plain vector store. Streaming stores are weakly ordered:
// RADIX_SORT_STREAM_FENCE (sfence on x86) makes them visible before the kernel ends.
#if defined(__has_builtin)
#if __has_builtin(__builtin_nontemporal_store)
#define RADIX_SORT_STREAM(value, pointer) __builtin_nontemporal_store((value), (pointer))
#if defined(__x86_64__) && __has_builtin(__builtin_ia32_sfence)
#define RADIX_SORT_STREAM_FENCE() __builtin_ia32_sfence()
#endif
#endif
#endif
#ifndef RADIX_SORT_STREAM
#define RADIX_SORT_STREAM(value, pointer) (*(pointer) = (value))
#endif
#ifndef RADIX_SORT_STREAM_FENCE
#define RADIX_SORT_STREAM_FENCE() mem_fence(CLK_GLOBAL_MEM_FENCE)
#endif

// Software write-combining for the cpu scatter: entries of digit d collect in a private line
// (line_keys / line_values, RADIX_SORT_LINE entries per digit) and leave as one aligned
// streaming store of the whole line (vector type KEY16) once it is full, so a scatter touches
// one output line at a time per digit instead of 2 x 256 lines at random. A line that begins
// before first[d] (another block's) is written entry by entry instead.
#define RADIX_SORT_WC_PUT(KEY16, out_keys, out_values, line_keys, line_values, first, d, p, key, \
                          value)                                                                 \
  do {                                                                                           \
    const uint slot_ = (p) % RADIX_SORT_LINE;                                                    \
    line_keys[(d)*RADIX_SORT_LINE + slot_] = (key);                                              \
    line_values[(d)*RADIX_SORT_LINE + slot_] = (value);                                          \
    if (slot_ == RADIX_SORT_LINE - 1) {                                                          \
      const uint line_ = (p) - (RADIX_SORT_LINE - 1);                                            \
      if (line_ >= first[d]) {                                                                   \
        RADIX_SORT_STREAM(vload16(0, line_keys + (d)*RADIX_SORT_LINE),                           \
                          (__global KEY16*)(out_keys + line_));                                  \
        RADIX_SORT_STREAM(vload16(0, line_values + (d)*RADIX_SORT_LINE),                         \
                          (__global uint16*)(out_values + line_));                               \
      } else {                                                                                   \
        for (uint q_ = first[d]; q_ <= (p); ++q_) {                                              \
          out_keys[q_] = line_keys[(d)*RADIX_SORT_LINE + q_ % RADIX_SORT_LINE];                  \
          out_values[q_] = line_values[(d)*RADIX_SORT_LINE + q_ % RADIX_SORT_LINE];              \
        }                                                                                        \
      }                                                                                          \
    }                                                                                            \
  } while (0)

// Writes the partial last line of every digit (positions [line start or first[d], pos[d])).
#define RADIX_SORT_WC_FLUSH(out_keys, out_values, line_keys, line_values, first, pos, digits) \
  for (uint d_ = 0; d_ < (digits); ++d_) {                                                    \
    for (uint q_ = max(pos[d_] / RADIX_SORT_LINE * RADIX_SORT_LINE, first[d_]); q_ < pos[d_]; \
         ++q_) {                                                                              \
      out_keys[q_] = line_keys[d_ * RADIX_SORT_LINE + q_ % RADIX_SORT_LINE];                  \
      out_values[q_] = line_values[d_ * RADIX_SORT_LINE + q_ % RADIX_SORT_LINE];              \
    }                                                                                         \
  }

#include "group_scan.h"

// radix_sort_cpu_choose: keeps the split path of the cpu shape or falls back to plain passes.
// Index space: one work-item. Inputs: offsets (the scanned [digit][block] table of the top
//   digit, 2^digit_bits x blocks), n, units (compute units).
// Outputs: mode[0] = RADIX_SORT_PLAIN when one bucket holds more than n / units keys (it would
//   keep one core busy while the others idle), else RADIX_SORT_SPLIT.
__kernel void radix_sort_cpu_choose(__global const uint* offsets, uint blocks, uint digit_bits,
                                    uint n, uint units, __global uint* mode) {
  if (get_global_id(0) != 0) return;
  const uint digits = 1u << digit_bits;
  uint largest = 0;
  for (uint d = 0; d < digits; ++d) {
    const uint end = d + 1 < digits ? offsets[(d + 1) * blocks] : n;
    largest = max(largest, end - offsets[d * blocks]);
  }
  mode[0] = (ulong)largest * units > (ulong)n ? RADIX_SORT_PLAIN : RADIX_SORT_SPLIT;
}

// ---- the key-dependent kernels, once per key type -----------------------------------------------
//
// The cpu shape has three paths:
//   small: below SortConfig::small_below pairs, radix_sort_cpu_small makes every pass in one
//          work-item and one launch.
//   plain: the classic LSD passes, lowest digit first.
//   split: one pass on the top digit over the whole array (count, scan, scatter), then
//          radix_sort_cpu_buckets sorts each top-digit bucket by the lower digits while it
//          sits in one core's cache: one pass over memory instead of one per digit. The host
//          asks for it from SortConfig::split_min_count pairs on; radix_sort_cpu_choose then
//          picks plain instead when one bucket holds more than a core's share of the keys,
//          where that bucket would serialise on one core. The host reads the choice and
//          enqueues only the kernels of the path chosen.
// All paths make the same number of passes, so the result lands in the same buffer.
//
// radix_sort_cpu_count<BITS>: digit histograms of contiguous chunks.
// Index space: one work-item per block, any group size; items >= blocks return. Block b owns
//   keys [b * chunk, min((b + 1) * chunk, n)); the host makes every block non-empty.
// Inputs: keys[0, n), the digit (key >> shift) & (2^digit_bits - 1), digit_bits in 1..8.
// Outputs: table[d * blocks + b] = how many keys of block b have digit d. Four histograms,
//   summed at the end, break the store-to-load chains of repeated digits
//   (faster; docs/DECISIONS.md).
//
// radix_sort_cpu_scatter<BITS>: each block writes its chunk in order at its scanned offsets.
// Index space and blocks: as radix_sort_cpu_count.
// Inputs: keys, values[0, n); offsets = exclusive scan of the count table.
// Outputs: out_keys, out_values[0, n), stably sorted by the digit. Writes go through a private
//   16-entry line per digit (software write-combining) and leave as whole aligned lines,
//   streamed past the cache where the compiler offers it: faster than scattered stores on
//   PoCL (docs/DECISIONS.md).
//
// radix_sort_cpu_buckets<BITS>: sorts each top-digit bucket by the bits below it (split only).
// Index space: one work-item per bucket (2^top_bits items, any group size). Bucket t is
//   [offsets[t * blocks], offsets[(t + 1) * blocks]) (up to n for the last one), contiguous
//   after the top-digit scatter.
// Inputs: keys, values holding the top-digit pass output; low_bits (the bits below the top
//   digit, sorted in passes of bits_per_pass, the last pass taking what is left).
// Work: each pass scatters the bucket stably between the two buffers, inside its range, and
//   counts the next pass's digits on the way (a bucket's histogram does not depend on its
//   order), so every pass reads the bucket once.
// Outputs: the bucket sorted, in out_* after an odd number of low passes and in keys/values
//   after an even number; the same for every bucket.
//
// radix_sort_cpu_small<BITS>: the whole sort by one work-item (few pairs).
// Index space: one work-item (others return). Inputs: keys, values[0, n); significant_bits, in
//   passes of bits_per_pass (the last takes what is left), as cpu_buckets' low passes over
//   the range [0, n). Outputs: as cpu_buckets: the pairs sorted in out_* after an odd number of
//   passes, in keys/values after an even number, where the plain passes would leave them.
//
// radix_sort_gpu_count<BITS>: digit histograms of tiles, in local memory.
// Index space: one work-group of L items per tile of tile = L * per_item keys; group g owns keys
//   [g * tile, min((g + 1) * tile, n)). Items read the tile with stride L (coalesced).
// Inputs: keys[0, n), shift, digit_bits in 1..8. Outputs: table[d * groups + g] = how many keys
//   of tile g have digit d. Local: hist, 2^digit_bits uints. The local atomics only count;
//   their order does not matter.
//
// radix_sort_gpu_scatter<BITS>: stable local sort of each tile, then write-out.
// Index space: as radix_sort_gpu_count.
// Inputs: keys, values[0, n); table (the count table) and offsets (its exclusive scan).
// Steps: load the tile into local memory, padding past n with all-ones keys (they rank last in
//   every step and are never written); sort it stably by the digit, 4 bits at a time: work-item
//   i counts the digits of its run [i * per_item, (i + 1) * per_item) into column i of a
//   [bin][item] table, the group scans that table and each item moves its run to the scanned
//   positions, ping-ponging between two local tiles; finally tile position j with digit d goes
//   to offsets[d][g] + j - (first tile position of digit d).
// Outputs: out_keys, out_values[0, n), stably sorted by the digit.
// Local: tile_keys (2 * tile keys), tile_values (2 * tile uints), counts (2^min(4, digit_bits)
//   * L uints), starts (2^digit_bits uints), tmp (L uints).
#define RADIX_SORT_KEY_KERNELS(KEY, KEY16, BITS)                                                  \
  __kernel void radix_sort_cpu_count##BITS(__global const KEY* keys, uint n, uint chunk,          \
                                           uint blocks, uint shift, uint digit_bits,              \
                                           __global uint* table) {                                \
    const uint block = get_global_id(0);                                                          \
    if (block >= blocks) return;                                                                  \
    const uint digits = 1u << digit_bits;                                                         \
    const KEY mask = (KEY)(digits - 1u);                                                          \
    uint hist[4 * RADIX_SORT_MAX_DIGITS];                                                         \
    for (uint d = 0; d < 4 * digits; ++d) hist[d] = 0;                                            \
    const uint begin = block * chunk;                                                             \
    const uint end = min(begin + chunk, n);                                                       \
    uint i = begin;                                                                               \
    for (; i + 4 <= end; i += 4) {                                                                \
      ++hist[(uint)((keys[i] >> shift) & mask)];                                                  \
      ++hist[digits + (uint)((keys[i + 1] >> shift) & mask)];                                     \
      ++hist[2 * digits + (uint)((keys[i + 2] >> shift) & mask)];                                 \
      ++hist[3 * digits + (uint)((keys[i + 3] >> shift) & mask)];                                 \
    }                                                                                             \
    for (; i < end; ++i) ++hist[(uint)((keys[i] >> shift) & mask)];                               \
    for (uint d = 0; d < digits; ++d) {                                                           \
      table[d * blocks + block] =                                                                 \
          hist[d] + hist[digits + d] + hist[2 * digits + d] + hist[3 * digits + d];               \
    }                                                                                             \
  }                                                                                               \
                                                                                                  \
  __kernel void radix_sort_cpu_scatter##BITS(                                                     \
      __global const KEY* keys, __global const uint* values, __global KEY* out_keys,              \
      __global uint* out_values, uint n, uint chunk, uint blocks, uint shift, uint digit_bits,    \
      __global const uint* offsets) {                                                             \
    const uint block = get_global_id(0);                                                          \
    if (block >= blocks) return;                                                                  \
    const uint digits = 1u << digit_bits;                                                         \
    const KEY mask = (KEY)(digits - 1u);                                                          \
    uint pos[RADIX_SORT_MAX_DIGITS];   /* next output position of each digit */                   \
    uint first[RADIX_SORT_MAX_DIGITS]; /* this block's first position of each digit */            \
    KEY line_keys[RADIX_SORT_MAX_DIGITS * RADIX_SORT_LINE];                                       \
    uint line_values[RADIX_SORT_MAX_DIGITS * RADIX_SORT_LINE];                                    \
    for (uint d = 0; d < digits; ++d) first[d] = pos[d] = offsets[d * blocks + block];            \
    const uint begin = block * chunk;                                                             \
    const uint end = min(begin + chunk, n);                                                       \
    for (uint i = begin; i < end; ++i) {                                                          \
      const KEY key = keys[i];                                                                    \
      const uint d = (uint)((key >> shift) & mask);                                               \
      const uint p = pos[d]++;                                                                    \
      RADIX_SORT_WC_PUT(KEY16, out_keys, out_values, line_keys, line_values, first, d, p, key,    \
                        values[i]);                                                               \
    }                                                                                             \
    RADIX_SORT_WC_FLUSH(out_keys, out_values, line_keys, line_values, first, pos, digits)         \
    RADIX_SORT_STREAM_FENCE();                                                                    \
  }                                                                                               \
                                                                                                  \
  /* Sorts keys[begin, end) (with values) stably by the low `low_bits` bits, bits_per_pass at     \
     a time, ping-ponging with out_* inside the range (the result: see cpu_buckets). */           \
  inline void radix_sort_cpu_range##BITS(                                                         \
      __global KEY* keys, __global uint* values, __global KEY* out_keys,                          \
      __global uint* out_values, uint begin, uint end, uint low_bits, uint bits_per_pass) {       \
    const uint passes = (low_bits + bits_per_pass - 1) / bits_per_pass;                           \
    /* pos: the current pass's counts, then positions; next: the next pass's counts, gathered     \
       while the current pass scatters (the histogram of a bucket does not depend on order) */    \
    uint pos[RADIX_SORT_MAX_DIGITS];                                                              \
    uint next[RADIX_SORT_MAX_DIGITS];                                                             \
    for (uint d = 0; d < RADIX_SORT_MAX_DIGITS; ++d) pos[d] = 0;                                  \
    const KEY mask0 = (KEY)((1u << min(bits_per_pass, low_bits)) - 1u);                           \
    for (uint i = begin; i < end; ++i) ++pos[(uint)(keys[i] & mask0)];                            \
    __global KEY* src_keys = keys;                                                                \
    __global uint* src_values = values;                                                           \
    __global KEY* dst_keys = out_keys;                                                            \
    __global uint* dst_values = out_values;                                                       \
    for (uint p = 0; p < passes; ++p) {                                                           \
      const uint shift = p * bits_per_pass;                                                       \
      const KEY mask = (KEY)((1u << min(bits_per_pass, low_bits - shift)) - 1u);                  \
      /* the last pass counts nothing: shift 0, mask 0 */                                         \
      const uint next_shift = p + 1 < passes ? shift + bits_per_pass : 0u;                        \
      const KEY next_mask =                                                                       \
          p + 1 < passes                                                                          \
              ? (KEY)((1u << min(bits_per_pass, low_bits - shift - bits_per_pass)) - 1u)          \
              : (KEY)0;                                                                           \
      uint run = begin;                                                                           \
      for (uint d = 0; d <= (uint)mask; ++d) {                                                    \
        const uint count = pos[d];                                                                \
        pos[d] = run;                                                                             \
        run += count;                                                                             \
        next[d] = 0;                                                                              \
      }                                                                                           \
      for (uint d = (uint)mask + 1; d < RADIX_SORT_MAX_DIGITS; ++d) next[d] = 0;                  \
      for (uint i = begin; i < end; ++i) {                                                        \
        const KEY key = src_keys[i];                                                              \
        const uint q = pos[(uint)((key >> shift) & mask)]++;                                      \
        ++next[(uint)((key >> next_shift) & next_mask)];                                          \
        dst_keys[q] = key;                                                                        \
        dst_values[q] = src_values[i];                                                            \
      }                                                                                           \
      for (uint d = 0; d < RADIX_SORT_MAX_DIGITS; ++d) pos[d] = next[d];                          \
      __global KEY* swap_keys = src_keys;                                                         \
      src_keys = dst_keys;                                                                        \
      dst_keys = swap_keys;                                                                       \
      __global uint* swap_values = src_values;                                                    \
      src_values = dst_values;                                                                    \
      dst_values = swap_values;                                                                   \
    }                                                                                             \
  }                                                                                               \
                                                                                                  \
  __kernel void radix_sort_cpu_buckets##BITS(__global KEY* keys, __global uint* values,           \
                                             __global KEY* out_keys, __global uint* out_values,   \
                                             uint n, __global const uint* offsets, uint blocks,   \
                                             uint top_bits, uint low_bits, uint bits_per_pass) {  \
    const uint bucket = get_global_id(0);                                                         \
    const uint buckets = 1u << top_bits;                                                          \
    if (bucket >= buckets) return;                                                                \
    const uint begin = offsets[bucket * blocks];                                                  \
    const uint end = bucket + 1 < buckets ? offsets[(bucket + 1) * blocks] : n;                   \
    radix_sort_cpu_range##BITS(keys, values, out_keys, out_values, begin, end, low_bits,          \
                               bits_per_pass);                                                    \
  }                                                                                               \
                                                                                                  \
  __kernel void radix_sort_cpu_small##BITS(__global KEY* keys, __global uint* values,             \
                                           __global KEY* out_keys, __global uint* out_values,     \
                                           uint n, uint significant_bits, uint bits_per_pass) {   \
    if (get_global_id(0) != 0) return;                                                            \
    radix_sort_cpu_range##BITS(keys, values, out_keys, out_values, 0, n, significant_bits,        \
                               bits_per_pass);                                                    \
  }                                                                                               \
                                                                                                  \
  __kernel void radix_sort_gpu_count##BITS(__global const KEY* keys, uint n, uint per_item,       \
                                           uint shift, uint digit_bits, __global uint* table,     \
                                           __local uint* hist) {                                  \
    const uint lid = get_local_id(0);                                                             \
    const uint size = get_local_size(0);                                                          \
    const uint group = get_group_id(0);                                                           \
    const uint groups = get_num_groups(0);                                                        \
    const uint digits = 1u << digit_bits;                                                         \
    const KEY mask = (KEY)(digits - 1u);                                                          \
    for (uint d = lid; d < digits; d += size) hist[d] = 0;                                        \
    barrier(CLK_LOCAL_MEM_FENCE);                                                                 \
    const uint tile = size * per_item;                                                            \
    const uint base = group * tile;                                                               \
    const uint count = min(tile, n - base);                                                       \
    for (uint j = lid; j < count; j += size) {                                                    \
      atomic_inc(&hist[(uint)((keys[base + j] >> shift) & mask)]);                                \
    }                                                                                             \
    barrier(CLK_LOCAL_MEM_FENCE);                                                                 \
    for (uint d = lid; d < digits; d += size) table[d * groups + group] = hist[d];                \
  }                                                                                               \
                                                                                                  \
  __kernel void radix_sort_gpu_scatter##BITS(                                                     \
      __global const KEY* keys, __global const uint* values, __global KEY* out_keys,              \
      __global uint* out_values, uint n, uint per_item, uint shift, uint digit_bits,              \
      __global const uint* table, __global const uint* offsets, __local KEY* tile_keys,           \
      __local uint* tile_values, __local uint* counts, __local uint* starts, __local uint* tmp) { \
    const uint lid = get_local_id(0);                                                             \
    const uint size = get_local_size(0);                                                          \
    const uint group = get_group_id(0);                                                           \
    const uint groups = get_num_groups(0);                                                        \
    const uint digits = 1u << digit_bits;                                                         \
    const uint tile = size * per_item;                                                            \
    const uint base = group * tile;                                                               \
    const uint count = min(tile, n - base);                                                       \
    __local KEY* src_keys = tile_keys;                                                            \
    __local KEY* dst_keys = tile_keys + tile;                                                     \
    __local uint* src_values = tile_values;                                                       \
    __local uint* dst_values = tile_values + tile;                                                \
    for (uint j = lid; j < tile; j += size) {                                                     \
      src_keys[j] = j < count ? keys[base + j] : (KEY)(~(KEY)0);                                  \
      src_values[j] = j < count ? values[base + j] : 0u;                                          \
    }                                                                                             \
    /* starts[d]: first tile position of digit d, then the shift to its global position */        \
    for (uint d = lid; d < digits; d += size) starts[d] = table[d * groups + group];              \
    barrier(CLK_LOCAL_MEM_FENCE);                                                                 \
    radix_sort_local_scan(starts, digits, tmp);                                                   \
    for (uint d = lid; d < digits; d += size) {                                                   \
      starts[d] = offsets[d * groups + group] - starts[d];                                        \
    }                                                                                             \
    const uint first = lid * per_item;                                                            \
    for (uint sub = 0; sub < digit_bits; sub += RADIX_SORT_SUB_BITS) {                            \
      const uint bins = 1u << min((uint)RADIX_SORT_SUB_BITS, digit_bits - sub);                   \
      const KEY sub_mask = (KEY)(bins - 1u);                                                      \
      const uint sub_shift = shift + sub;                                                         \
      for (uint b = 0; b < bins; ++b) counts[b * size + lid] = 0;                                 \
      for (uint k = 0; k < per_item; ++k) {                                                       \
        ++counts[(uint)((src_keys[first + k] >> sub_shift) & sub_mask) * size + lid];             \
      }                                                                                           \
      barrier(CLK_LOCAL_MEM_FENCE);                                                               \
      radix_sort_local_scan(counts, bins* size, tmp);                                             \
      for (uint k = 0; k < per_item; ++k) {                                                       \
        const KEY key = src_keys[first + k];                                                      \
        const uint p = counts[(uint)((key >> sub_shift) & sub_mask) * size + lid]++;              \
        dst_keys[p] = key;                                                                        \
        dst_values[p] = src_values[first + k];                                                    \
      }                                                                                           \
      barrier(CLK_LOCAL_MEM_FENCE);                                                               \
      __local KEY* swap_keys = src_keys;                                                          \
      src_keys = dst_keys;                                                                        \
      dst_keys = swap_keys;                                                                       \
      __local uint* swap_values = src_values;                                                     \
      src_values = dst_values;                                                                    \
      dst_values = swap_values;                                                                   \
    }                                                                                             \
    const KEY mask = (KEY)(digits - 1u);                                                          \
    for (uint j = lid; j < count; j += size) {                                                    \
      const KEY key = src_keys[j];                                                                \
      const uint p = starts[(uint)((key >> shift) & mask)] + j;                                   \
      out_keys[p] = key;                                                                          \
      out_values[p] = src_values[j];                                                              \
    }                                                                                             \
  }

RADIX_SORT_KEY_KERNELS(uint, uint16, 32)
RADIX_SORT_KEY_KERNELS(ulong, ulong16, 64)
