#include "linetrack/vision/width_gate.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

namespace linetrack::vision {

void gate_widths_rt(std::span<RowStatus> status, std::span<const double> width,
                    double tolerance) noexcept {
  if (tolerance <= 0.0) {
    return;
  }
  const std::size_t rows = std::min({status.size(), width.size(), kMaxGatedRows});
  std::array<double, kMaxGatedRows> sorted{};
  std::size_t n = 0;
  for (std::size_t i = 0; i < rows; ++i) {
    if (status[i] == RowStatus::kOk) {
      sorted[n++] = width[i];
    }
  }
  if (n < 3) {
    return;
  }
  std::sort(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(n));
  const double median = n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
  for (std::size_t i = 0; i < rows; ++i) {
    if (status[i] == RowStatus::kOk && std::abs(width[i] - median) > tolerance * median) {
      status[i] = RowStatus::kBadWidth;
    }
  }
}

}  // namespace linetrack::vision
