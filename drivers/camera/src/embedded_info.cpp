#include "linetrack/drivers/camera/embedded_info.hpp"

#include <algorithm>
#include <array>

namespace linetrack::drivers {
namespace {
constexpr std::array<std::uint8_t, 4> kMagic{'L', 'T', 'E', 'I'};
}  // namespace

void write_embedded_info(std::span<std::uint8_t> row0, const EmbeddedInfo& info) noexcept {
  if (row0.size() < kEmbeddedInfoPixels) {
    return;
  }
  std::copy(kMagic.begin(), kMagic.end(), row0.begin());
  for (std::size_t i = 0; i < 4; ++i) {
    row0[4 + i] = static_cast<std::uint8_t>(info.counter >> (8U * i));
  }
  for (std::size_t i = 0; i < 8; ++i) {
    row0[8 + i] = static_cast<std::uint8_t>(info.exposure_ns >> (8U * i));
  }
}

std::optional<EmbeddedInfo> read_embedded_info(std::span<const std::uint8_t> row0) noexcept {
  if (row0.size() < kEmbeddedInfoPixels ||
      !std::equal(kMagic.begin(), kMagic.end(), row0.begin())) {
    return std::nullopt;
  }
  EmbeddedInfo info;
  for (std::size_t i = 0; i < 4; ++i) {
    info.counter |= static_cast<std::uint32_t>(row0[4 + i]) << (8U * i);
  }
  for (std::size_t i = 0; i < 8; ++i) {
    info.exposure_ns |= static_cast<std::uint64_t>(row0[8 + i]) << (8U * i);
  }
  return info;
}

}  // namespace linetrack::drivers
