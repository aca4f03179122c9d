#pragma once
/// @file
/// An embedded frame counter: the trigger count a frame was exposed for, written by the camera
/// into the first kFrameTagPixels pixels of row 0 (the magic "LTFT", then the count as eight
/// little-endian bytes), as industrial cameras embed frame counters in their pixels. linetrack's
/// own camera emulators (the simulated cell over GigE Vision, or into a V4L2 output) write it;
/// the V4L2 driver reads it to see repeated and skipped frames and to tie a frame to its
/// trigger. The vision never reads there (edge margin; the line runs through the middle).

#include <cstddef>
#include <cstdint>
#include <span>

namespace linetrack::drivers {

inline constexpr std::size_t kFrameTagPixels = 12;
/// Writes @p count into @p row0 (no-op when the row is too short). RT-safe.
void write_frame_tag(std::span<std::uint8_t> row0, std::int64_t count) noexcept;
/// The count in a tagged row 0; -1 when it carries no tag. RT-safe.
std::int64_t read_frame_tag(std::span<const std::uint8_t> row0) noexcept;

}  // namespace linetrack::drivers
