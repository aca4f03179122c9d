#pragma once
/// @file
/// The simulator's truth tag: the loop slot (tick) whose trigger a served frame was exposed for,
/// written by linetrack's camera emulators (the simulated cell over GigE Vision, or into a V4L2
/// output) into row 0 at pixels [kFrameTagOffset, kFrameTagOffset + kFrameTagPixels) (the magic
/// "LTFT", then the tick as eight little-endian bytes), right of where a camera's embedded
/// information goes (embedded_info.hpp). Evaluation truth only: the session and trigger-test read
/// it to count frames used for another slot than their own; no driver reads it. The vision never
/// reads row 0's edge (margin; the line runs through the middle).

#include <cstddef>
#include <cstdint>
#include <span>

namespace linetrack::drivers {

inline constexpr std::size_t kFrameTagOffset = 32;
inline constexpr std::size_t kFrameTagPixels = 12;
/// Writes @p count into @p row0 (no-op when the row is too short). RT-safe.
void write_frame_tag(std::span<std::uint8_t> row0, std::int64_t count) noexcept;
/// The count in a tagged row 0; -1 when it carries no tag. RT-safe.
std::int64_t read_frame_tag(std::span<const std::uint8_t> row0) noexcept;

}  // namespace linetrack::drivers
