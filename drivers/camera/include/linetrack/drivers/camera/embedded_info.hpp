#pragma once
/// @file
/// A camera's embedded image information: what industrial cameras write into the first pixels
/// of each frame when told to (FLIR/Point Grey "embedded image information", the frame counter
/// and time stamp; Basler and others send the same as chunk data). Here: the magic "LTEI", the
/// camera's frame counter (its exposures since it started streaming, four little-endian bytes)
/// and its exposure stamp (the start of the exposure on the camera's clock in ns, eight
/// little-endian bytes): kEmbeddedInfoPixels pixels at the start of row 0.
///
/// The camera knows nothing of the loop: the counter counts what it exposed, never the loop's
/// slot; which trigger a frame answered is for the driver to decide from the stamp (and the
/// counter tells repeated captures and frames the camera exposed but nobody captured). The
/// simulator's truth tag (frame_tag.hpp) lies further right in the same row and is read by the
/// evaluation only.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>

namespace linetrack::drivers {

inline constexpr std::size_t kEmbeddedInfoPixels = 16;

struct EmbeddedInfo {
  std::uint32_t counter = 0;      ///< the camera's exposures since stream start (0 = the first)
  std::uint64_t exposure_ns = 0;  ///< start of the exposure, camera clock
};

/// Writes @p info into @p row0 (no-op when the row is too short). RT-safe.
void write_embedded_info(std::span<std::uint8_t> row0, const EmbeddedInfo& info) noexcept;
/// The information of a row 0 that carries it; empty otherwise. RT-safe.
std::optional<EmbeddedInfo> read_embedded_info(std::span<const std::uint8_t> row0) noexcept;

}  // namespace linetrack::drivers
