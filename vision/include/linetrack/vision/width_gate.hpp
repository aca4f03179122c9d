#pragma once
/// @file
/// The width gate over one frame's rows: the cable is about as wide in every row of a frame, so
/// a run much narrower or wider than the frame's median is not the cable as a whole (cut by a
/// cover's edge, merged with a crossing cable, split by a glint) and gives no line point.

#include <cstddef>
#include <span>

#include "linetrack/vision/line_extractor.hpp"

namespace linetrack::vision {

/// The most rows one frame gates (the look-ahead's rows plus one).
inline constexpr std::size_t kMaxGatedRows = 64;

/// Sets @p status to kBadWidth for each kOk row whose @p width differs from the median of the kOk
/// rows' widths by more than @p tolerance of it; with fewer than 3 kOk rows, or @p tolerance 0,
/// nothing changes. Rows beyond kMaxGatedRows are left as they are. RT-safe.
void gate_widths_rt(std::span<RowStatus> status, std::span<const double> width,
                    double tolerance) noexcept;

}  // namespace linetrack::vision
