#pragma once
/// @file
/// Row-wise extraction of a dark line on a bright background: the sub-pixel column of the line
/// in a requested image row, with a search window and a validity test.

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>

#include "linetrack/vision/intrinsics.hpp"

namespace linetrack::vision {

/// Why a row did or did not give a line position.
enum class RowStatus : std::uint8_t {
  kOk,
  kOutsideImage,    ///< the requested row is not in the image
  kNoContrast,      ///< darkest value not far enough below the background
  kBadWidth,        ///< dark run narrower or wider than configured
  kAtWindowBorder,  ///< the dark run touches the search window border
  kGlint,           ///< a pixel in the window far brighter than the background (a glint)
  kSecondLine,      ///< a second dark run in the window (a crossing cable, a split run)
};

[[nodiscard]] std::string_view to_string(RowStatus status) noexcept;
inline constexpr std::size_t kRowStatusCount = 7;

struct ExtractorConfig {
  /// Half width of the search window around the predicted column (px).
  int search_halfwidth_px = 30;
  /// Minimum of background minus darkest (grey levels).
  double min_contrast = 40.0;
  double min_width_px = 2.0;
  double max_width_px = 25.0;
  /// Pixels beyond each half-level edge that enter the centroid (px).
  double edge_margin_px = 3.0;
  /// A pixel of the window brighter than the background there by more than this (grey levels)
  /// is a glint: the row gives no line point (0: no test).
  double glint_margin = 40.0;
  /// A second dark run in the window (below the half level outside the run) gives no line point.
  /// Always on in the loop; the tests switch it off to show what it prevents.
  bool refuse_second_run = true;
  /// The loop's width gate over one frame's rows: a run whose width differs from the median of
  /// the frame's measured rows by more than this fraction gives no line point (0: no gate).
  double max_width_deviation = 0.0;
};

struct RowMeasurement {
  RowStatus status = RowStatus::kOutsideImage;
  double column_px = 0.0;  ///< sub-pixel column of the line centre
  double contrast = 0.0;
  double width_px = 0.0;
};

/// Stateless row measurement. RT-safe.
class LineExtractor {
 public:
  explicit LineExtractor(const ExtractorConfig& config) : config_(config) {}

  /// Finds the line in @p row (one image row of Mono8 pixels) within
  /// [predicted - halfwidth, predicted + halfwidth]; a negative prediction searches the row.
  /// Windows up to 4098 pixels (camera.width_px allows 4096) are searched whole; in a longer one
  /// the darkest point is looked for in its first 4096 only.
  [[nodiscard]] RowMeasurement measure_rt(std::span<const std::uint8_t> row,
                                          double predicted_column) const noexcept;
  /// The columns [first, last] of a row of @p width pixels that measure_rt reads for
  /// @p predicted_column (the whole row for a negative one); nothing else of the row enters.
  struct Window {
    int first = 0;
    int last = -1;
  };
  [[nodiscard]] Window window(int width, double predicted_column) const noexcept;

  [[nodiscard]] const ExtractorConfig& config() const noexcept { return config_; }

 private:
  ExtractorConfig config_;
};

}  // namespace linetrack::vision
