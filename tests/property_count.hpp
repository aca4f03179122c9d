#pragma once
// Seeded property tests run a small count locally and a large one in CI:
// LINETRACK_PROPERTY_SCALE multiplies the default count (CI sets 10).
#include <cstdlib>
#include <string>

namespace linetrack::tests {
inline std::size_t property_count(std::size_t base) {
  const char* s = std::getenv("LINETRACK_PROPERTY_SCALE");
  const std::size_t scale = s != nullptr ? std::stoul(s) : 1;
  return base * (scale == 0 ? 1 : scale);
}
}  // namespace linetrack::tests
