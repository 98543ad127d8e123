// A small random number generator whose output is the same on every platform, for the
// procedural scenes. The standard distributions are implementation-defined, so they are not
// used anywhere a seed must reproduce a scene.
#pragma once

#include <cstdint>

namespace clbvh::detail {

/// PCG32 (O'Neill 2014, "PCG: A Family of Simple Fast Space-Efficient Statistically Good
/// Algorithms for Random Number Generation", the pcg32_random_r / pcg32_srandom_r pair of the
/// reference C implementation): 64-bit LCG state, XSH-RR output. Pcg32(42, 54) yields
/// 0xa15c02b7, 0x7b47f409, 0xba1d3330, ... like the reference demo.
class Pcg32 {
 public:
  /// `seed` picks the starting state, `stream` one of 2^63 independent sequences.
  explicit Pcg32(std::uint64_t seed, std::uint64_t stream = 0x5851f42d4c957f2dull)
      : inc_((stream << 1u) | 1u) {
    next_u32();
    state_ += seed;
    next_u32();
  }

  /// The next 32 uniformly distributed bits.
  std::uint32_t next_u32() {
    const std::uint64_t old = state_;
    state_ = old * 6364136223846793005ull + inc_;
    const auto xorshifted = static_cast<std::uint32_t>(((old >> 18u) ^ old) >> 27u);
    const auto rot = static_cast<std::uint32_t>(old >> 59u);
    return (xorshifted >> rot) | (xorshifted << ((32u - rot) & 31u));
  }

  /// A float uniform in [0, 1): the top 24 bits times 2^-24, so every value is exact.
  float next_float() { return static_cast<float>(next_u32() >> 8u) * 0x1p-24f; }

 private:
  std::uint64_t state_ = 0;
  std::uint64_t inc_;
};

}  // namespace clbvh::detail
