#include "linetrack/firmware/progress.hpp"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace linetrack::firmware {

Progress::Progress(std::string label) : Progress(std::move(label), ::isatty(STDERR_FILENO) == 1) {}

Progress::Progress(std::string label, bool enabled)
    : label_(std::move(label)), enabled_(enabled), start_(std::chrono::steady_clock::now()) {}

Progress::~Progress() {
  if (enabled_ && drawn_ > 0) {
    std::fputs("\r\033[K", stderr);
    std::fflush(stderr);
  }
}

void Progress::update(double done, double total, const std::string& detail) {
  if (!enabled_) {
    return;
  }
  const auto now = std::chrono::steady_clock::now();
  if (drawn_ > 0 && now - last_ < std::chrono::milliseconds(200)) {
    return;
  }
  last_ = now;
  ++drawn_;
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  if (total > 0.0) {
    const double f = std::clamp(done / total, 0.0, 1.0);
    const double left = f > 0.0 ? elapsed * (1.0 - f) / f : NAN;
    std::fprintf(stderr, "\r\033[K%s: %5.1f %%%s%s, %.0f s elapsed", label_.c_str(), 100.0 * f,
                 detail.empty() ? "" : " ", detail.c_str(), elapsed);
    if (std::isfinite(left)) {
      std::fprintf(stderr, ", ~%.0f s left", left);
    }
  } else {
    std::fprintf(stderr, "\r\033[K%s: %.0f%s%s, %.0f s elapsed", label_.c_str(), done,
                 detail.empty() ? "" : " ", detail.c_str(), elapsed);
  }
  std::fflush(stderr);
}

}  // namespace linetrack::firmware
