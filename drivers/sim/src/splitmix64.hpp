#pragma once
// Private to the simulator's renderer: the hash behind its noise walk and its surface patterns.

#include <cstdint>

namespace linetrack::drivers::sim::detail {

/// SplitMix64's output function (Steele, Lea, Flood 2014): a fast, well-mixed 64-bit hash.
[[nodiscard]] constexpr std::uint64_t splitmix64(std::uint64_t x) noexcept {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30U)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27U)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31U);
}

}  // namespace linetrack::drivers::sim::detail
