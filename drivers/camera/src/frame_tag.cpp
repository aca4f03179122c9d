#include "linetrack/drivers/camera/frame_tag.hpp"

#include <algorithm>
#include <array>

namespace linetrack::drivers {
namespace {
constexpr std::array<std::uint8_t, 4> kMagic{'L', 'T', 'F', 'T'};
}  // namespace

void write_frame_tag(std::span<std::uint8_t> row0, std::int64_t count) noexcept {
  if (row0.size() < kFrameTagOffset + kFrameTagPixels) {
    return;
  }
  row0 = row0.subspan(kFrameTagOffset);
  std::copy(kMagic.begin(), kMagic.end(), row0.begin());
  const auto v = static_cast<std::uint64_t>(count);
  for (std::size_t i = 0; i < 8; ++i) {
    row0[4 + i] = static_cast<std::uint8_t>(v >> (8U * i));
  }
}

std::int64_t read_frame_tag(std::span<const std::uint8_t> row0) noexcept {
  if (row0.size() < kFrameTagOffset + kFrameTagPixels) {
    return -1;
  }
  row0 = row0.subspan(kFrameTagOffset);
  if (!std::equal(kMagic.begin(), kMagic.end(), row0.begin())) {
    return -1;
  }
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < 8; ++i) {
    v |= static_cast<std::uint64_t>(row0[4 + i]) << (8U * i);
  }
  return static_cast<std::int64_t>(v);
}

}  // namespace linetrack::drivers
