#include "linetrack/vision/width_gate.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

namespace linetrack::vision {

double gate_widths_rt(std::span<RowStatus> status, std::span<const double> width, double tolerance,
                      double reference) noexcept {
  if (tolerance <= 0.0) {
    return 0.0;
  }
  const std::size_t rows = std::min({status.size(), width.size(), kMaxGatedRows});
  std::array<double, kMaxGatedRows> sorted{};
  std::size_t n = 0;
  bool second_run = false;
  for (std::size_t i = 0; i < rows; ++i) {
    if (status[i] == RowStatus::kOk) {
      sorted[n++] = width[i];
    }
    second_run = second_run || status[i] == RowStatus::kSecondLine;
  }
  double median = 0.0;
  if (n >= 3) {
    std::sort(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(n));
    median = n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
  }
  // Where another cable is in view its runs merged with the followed one's (wider, their centre
  // off) can be most of the frame's rows, and its median with them.
  const double judge = reference > 0.0 && (n < 3 || second_run) ? reference : median;
  if (judge > 0.0) {
    for (std::size_t i = 0; i < rows; ++i) {
      if (status[i] == RowStatus::kOk && std::abs(width[i] - judge) > tolerance * judge) {
        status[i] = RowStatus::kBadWidth;
      }
    }
  }
  return second_run ? 0.0 : median;
}

}  // namespace linetrack::vision
