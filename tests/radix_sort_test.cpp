// The device radix sort against std::stable_sort: sorted keys and the value permutation must
// match exactly, for both variants, several digit widths, work-group sizes and block counts.
#include "host/radix_sort.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <numeric>
#include <string>
#include <vector>

#include "lib/random.hpp"
#include "tests/support/test_context.hpp"

namespace clbvh {
namespace {

using detail::Buffer;
using detail::RadixSorter;
using detail::SortConfig;
using detail::SortVariant;

enum class Pattern { Random, AllEqual, Sorted, Reversed, FewDistinct };

template <class Key>
constexpr unsigned key_bits_of() {
  return sizeof(Key) * 8;
}

template <class Key>
Key low_mask(unsigned bits) {
  return bits >= key_bits_of<Key>() ? static_cast<Key>(~Key{0})
                                    : static_cast<Key>((Key{1} << bits) - 1);
}

// n keys of the pattern, using all bits of Key (Random) or spread over them.
template <class Key>
std::vector<Key> make_keys(Pattern pattern, std::size_t n, std::uint64_t seed) {
  detail::Pcg32 rng(seed);
  auto random_key = [&] {
    Key k = rng.next_u32();
    if constexpr (sizeof(Key) == 8) k = (k << 32) | rng.next_u32();
    return k;
  };
  std::vector<Key> keys(n);
  for (std::size_t i = 0; i < n; ++i) {
    switch (pattern) {
      case Pattern::Random:
        keys[i] = random_key();
        break;
      case Pattern::AllEqual:
        keys[i] = static_cast<Key>(0x9E3779B97F4A7C15ull);
        break;
      case Pattern::Sorted:
      case Pattern::Reversed:
        keys[i] = static_cast<Key>(i * 0x9E3779B1u);
        break;
      case Pattern::FewDistinct:
        keys[i] = static_cast<Key>(rng.next_u32() % 5) << 28;
        break;
    }
  }
  if (pattern == Pattern::Sorted) std::sort(keys.begin(), keys.end());
  if (pattern == Pattern::Reversed) std::sort(keys.rbegin(), keys.rend());
  return keys;
}

// Values that are not the index, so a sort that mixed up keys and values shows.
std::vector<std::uint32_t> make_values(std::size_t n) {
  std::vector<std::uint32_t> values(n);
  for (std::size_t i = 0; i < n; ++i) values[i] = static_cast<std::uint32_t>(i * 2654435761u);
  return values;
}

std::string describe(const SortConfig& c, std::size_t n, unsigned key_bits, unsigned sig) {
  const char* variant = c.variant == SortVariant::Cpu   ? "Cpu"
                        : c.variant == SortVariant::Gpu ? "Gpu"
                                                        : "Auto";
  return std::string(variant) + " split_min_count=" + std::to_string(c.split_min_count) +
         " small_below=" + std::to_string(c.small_below) + " n=" + std::to_string(n) +
         " key_bits=" + std::to_string(key_bits) + " significant=" + std::to_string(sig) +
         " bits_per_pass=" + std::to_string(c.bits_per_pass) + " local=" + std::to_string(c.local) +
         " blocks=" + std::to_string(c.blocks);
}

// Sorts keys with the device sorter and compares keys and values with std::stable_sort by the
// low `significant_bits` bits.
template <class Key>
void expect_sorted_like_stable_sort(const std::vector<Key>& keys, unsigned significant_bits,
                                    const SortConfig& config, RadixSorter& sorter) {
  const std::size_t n = keys.size();
  const std::vector<std::uint32_t> values = make_values(n);
  auto& ctx = test::test_context().impl();
  Buffer key_buffer, value_buffer;
  ctx.upload(key_buffer, std::span<const Key>(keys), "test keys");
  ctx.upload(value_buffer, std::span<const std::uint32_t>(values), "test values");
  sorter.sort(ctx, key_buffer, value_buffer, n, key_bits_of<Key>(), significant_bits, config);
  const auto got_keys = ctx.download<Key>(key_buffer, n, "sorted keys");
  const auto got_values = ctx.download<std::uint32_t>(value_buffer, n, "sorted values");

  const Key mask = low_mask<Key>(significant_bits);
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return (keys[a] & mask) < (keys[b] & mask);
  });
  const std::string what = describe(config, n, key_bits_of<Key>(), significant_bits);
  for (std::size_t i = 0; i < n; ++i) {
    if (got_keys[i] != keys[order[i]] || got_values[i] != values[order[i]]) {
      ADD_FAILURE() << what << ": first difference at " << i << ": got key " << got_keys[i]
                    << " value " << got_values[i] << ", expected key " << keys[order[i]]
                    << " value " << values[order[i]];
      return;
    }
  }
}

template <class Key>
void expect_sorted_like_stable_sort(const std::vector<Key>& keys, unsigned significant_bits,
                                    const SortConfig& config) {
  RadixSorter sorter;
  expect_sorted_like_stable_sort(keys, significant_bits, config, sorter);
}

SortConfig with(SortVariant variant, unsigned bits = 0, std::size_t local = 0,
                std::size_t blocks = 0) {
  SortConfig c;
  c.variant = variant;
  c.bits_per_pass = bits;
  c.local = local;
  c.blocks = blocks;
  return c;
}

// The four code paths, each forced here at every size: Cpu by one work-item (the default below
// 2^15 pairs), Cpu with plain LSD passes, Cpu split by the top digit first (the default from
// 2^15 on), and Gpu.
constexpr std::size_t kAlways = 1;  // split_min_count: split from 1 pair on
constexpr std::size_t kNever = std::numeric_limits<std::size_t>::max();
struct Shape {
  SortVariant variant;
  std::size_t split_min_count;
  std::size_t small_below;  // 1: never one work-item
};
const Shape kShapes[] = {{SortVariant::Cpu, kNever, kNever},
                         {SortVariant::Cpu, kNever, 1},
                         {SortVariant::Cpu, kAlways, 1},
                         {SortVariant::Gpu, 0, 0}};

SortConfig with(const Shape& shape, unsigned bits = 0, std::size_t local = 0,
                std::size_t blocks = 0) {
  SortConfig c = with(shape.variant, bits, local, blocks);
  c.split_min_count = shape.split_min_count;
  c.small_below = shape.small_below;
  return c;
}

TEST(RadixSort, SmallSizes) {
  for (const Shape& v : kShapes) {
    for (std::size_t n : {0, 1, 2, 3, 17, 1000}) {
      expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, n, n), 32, with(v));
      expect_sorted_like_stable_sort(make_keys<std::uint64_t>(Pattern::Random, n, n), 64, with(v));
    }
  }
}

TEST(RadixSort, MillionRandom32) {
  const auto keys = make_keys<std::uint32_t>(Pattern::Random, (1u << 20) + 3, 7);
  for (const Shape& v : kShapes) expect_sorted_like_stable_sort(keys, 32, with(v));
}

TEST(RadixSort, MillionRandom64) {
  const auto keys = make_keys<std::uint64_t>(Pattern::Random, (1u << 20) + 3, 8);
  for (const Shape& v : kShapes) expect_sorted_like_stable_sort(keys, 64, with(v, 8));
}

TEST(RadixSort, AutoPicksAVariant) {
  expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, 5000, 1), 32, {});
  expect_sorted_like_stable_sort(make_keys<std::uint64_t>(Pattern::Random, 5000, 2), 64, {});
}

TEST(RadixSort, Patterns) {
  for (const Shape& v : kShapes) {
    for (Pattern p :
         {Pattern::AllEqual, Pattern::Sorted, Pattern::Reversed, Pattern::FewDistinct}) {
      expect_sorted_like_stable_sort(make_keys<std::uint32_t>(p, 5003, 3), 32, with(v));
      expect_sorted_like_stable_sort(make_keys<std::uint64_t>(p, 5003, 4), 64, with(v));
    }
  }
}

TEST(RadixSort, FewerSignificantBits) {
  for (const Shape& v : kShapes) {
    // Morton-style keys: the unused high bits are zero.
    auto k30 = make_keys<std::uint32_t>(Pattern::Random, 5001, 5);
    for (auto& k : k30) k &= low_mask<std::uint32_t>(30);
    expect_sorted_like_stable_sort(k30, 30, with(v));
    auto k63 = make_keys<std::uint64_t>(Pattern::Random, 5001, 6);
    for (auto& k : k63) k &= low_mask<std::uint64_t>(63);
    expect_sorted_like_stable_sort(k63, 63, with(v));
    // High bits set but ignored for the order, and kept in the output.
    expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, 5001, 7), 13, with(v));
    expect_sorted_like_stable_sort(make_keys<std::uint64_t>(Pattern::Random, 5001, 8), 37, with(v));
  }
}

// The Cpu shape splits by the top digit first and falls back to plain LSD passes when one
// bucket is too large: both paths, and buckets of very different sizes, must sort alike.
TEST(RadixSort, SkewedTopDigit) {
  for (const Shape& v : kShapes) {
    for (double share : {0.0, 0.3, 0.6, 1.0}) {
      auto k32 = make_keys<std::uint32_t>(Pattern::Random, 20011, 18);
      auto k64 = make_keys<std::uint64_t>(Pattern::Random, 20011, 19);
      const auto heavy = static_cast<std::size_t>(share * static_cast<double>(k32.size()));
      for (std::size_t i = 0; i < heavy; ++i) {
        k32[i * 7919 % k32.size()] &= 0x00FFFFFFu;  // top byte 0
        k64[i * 7919 % k64.size()] &= 0x00FFFFFFFFFFFFFFull;
      }
      expect_sorted_like_stable_sort(k32, 32, with(v));
      expect_sorted_like_stable_sort(k64, 64, with(v));
      expect_sorted_like_stable_sort(k32, 30, with(v, 4));  // top digit = bits 26..29
    }
  }
}

TEST(RadixSort, OddPassCountEndsInTheCallersBuffers) {
  for (const Shape& v : kShapes) {
    // 3 passes of 8 bits, 5 of 4 bits, 1 pass of 1 bit.
    expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, 4000, 9), 24,
                                   with(v, 8));
    expect_sorted_like_stable_sort(make_keys<std::uint64_t>(Pattern::Random, 4000, 10), 20,
                                   with(v, 4));
    expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, 4000, 11), 1,
                                   with(v, 8));
  }
}

TEST(RadixSort, ZeroSignificantBitsLeavesPairsAsTheyAre) {
  for (const Shape& v : kShapes) {
    expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, 300, 12), 0, with(v));
  }
}

TEST(RadixSort, EveryDigitWidth) {
  for (const Shape& v : kShapes) {
    for (unsigned bits = 1; bits <= 8; ++bits) {
      expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, 2500, bits), 32,
                                     with(v, bits));
    }
    expect_sorted_like_stable_sort(make_keys<std::uint64_t>(Pattern::Random, 2500, 13), 64,
                                   with(v, 7));
  }
}

// Barrier and bounds bugs hide at one work-group size: sweep several, with the digit widths
// 4 and 8, over a size that is a multiple of no tile.
TEST(RadixSort, WorkGroupSizeSweep) {
  const auto k32 = make_keys<std::uint32_t>(Pattern::Random, 4099, 14);
  const auto k64 = make_keys<std::uint64_t>(Pattern::Random, 4099, 15);
  for (const Shape& v : kShapes) {
    for (std::size_t local : {1, 2, 7, 64, 256}) {
      for (unsigned bits : {4u, 8u}) {
        expect_sorted_like_stable_sort(k32, 32, with(v, bits, local));
        expect_sorted_like_stable_sort(k64, 64, with(v, bits, local));
      }
    }
  }
}

TEST(RadixSort, CpuBlockCounts) {
  const auto keys = make_keys<std::uint32_t>(Pattern::Random, 10007, 16);
  for (std::size_t blocks : {1, 2, 3, 16, 100, 5000, 1000000}) {
    for (const Shape& v : {kShapes[0], kShapes[1]}) {
      expect_sorted_like_stable_sort(keys, 32, with(v, 8, 0, blocks));
      expect_sorted_like_stable_sort(keys, 32, with(v, 4, 7, blocks));
    }
  }
}

TEST(RadixSort, GpuKeysPerWorkItem) {
  const auto keys = make_keys<std::uint64_t>(Pattern::Random, 10007, 17);
  for (std::size_t per_item : {1, 3, 8, 16}) {
    expect_sorted_like_stable_sort(keys, 64, with(SortVariant::Gpu, 4, 64, per_item));
    expect_sorted_like_stable_sort(keys, 64, with(SortVariant::Gpu, 8, 32, per_item));
  }
}

// One sorter, growing and shrinking sizes, odd and even pass counts: scratch buffers are
// reused and swapped without losing a result.
TEST(RadixSort, ReusedSorter) {
  RadixSorter sorter;
  std::uint64_t seed = 100;
  for (const Shape& v : kShapes) {
    for (std::size_t n : {5000, 70000, 10, 70001}) {
      expect_sorted_like_stable_sort(make_keys<std::uint32_t>(Pattern::Random, n, ++seed), 24,
                                     with(v), sorter);
      expect_sorted_like_stable_sort(make_keys<std::uint64_t>(Pattern::Random, n, ++seed), 64,
                                     with(v), sorter);
    }
  }
}

TEST(RadixSort, BadArgumentsThrow) {
  auto& ctx = test::test_context().impl();
  RadixSorter sorter;
  Buffer keys, values;
  ctx.ensure(keys, 100 * sizeof(std::uint64_t), "keys");
  ctx.ensure(values, 100 * sizeof(std::uint32_t), "values");
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 16, 16), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 0, 0), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 32, 33), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 64, 65), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 32, 32, with(SortVariant::Cpu, 9)), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 32, 32, with(SortVariant::Gpu, 16)), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 32, 32, with(static_cast<SortVariant>(7))),
               Error);
  // More pairs than the buffers hold.
  EXPECT_THROW(sorter.sort(ctx, keys, values, 101, 32, 32), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 201, 32, 32), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 101, 64, 64), Error);
  // A Gpu tile larger than any device's local memory.
  EXPECT_THROW(sorter.sort(ctx, keys, values, 10, 32, 32, with(SortVariant::Gpu, 4, 64, 1u << 20)),
               Error);
  // The same problems are reported even when there is nothing to sort.
  EXPECT_THROW(sorter.sort(ctx, keys, values, 0, 48, 48), Error);
  EXPECT_THROW(sorter.sort(ctx, keys, values, 0, 32, 32, with(SortVariant::Cpu, 9)), Error);
}

}  // namespace
}  // namespace clbvh
