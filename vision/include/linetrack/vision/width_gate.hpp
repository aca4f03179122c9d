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
/// rows' widths by more than @p tolerance of it. Where the median is not to be trusted the rows
/// are judged against @p reference instead, the median of an earlier frame (0: none): with fewer
/// than 3 kOk rows, and in a frame with a row refused for a second run (kSecondLine: another
/// cable in view, whose runs merged with the followed one's, twice as wide and their centre
/// pixels off, can be most of the frame's kOk rows). @p tolerance 0: nothing changes. Rows beyond
/// kMaxGatedRows are left as they are. Returns the frame's median where it is a reference for the
/// next frames (3 or more kOk rows, no second run), else 0. RT-safe.
double gate_widths_rt(std::span<RowStatus> status, std::span<const double> width, double tolerance,
                      double reference = 0.0) noexcept;

}  // namespace linetrack::vision
