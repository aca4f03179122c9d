#include "linetrack/vision/line_extractor.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

namespace linetrack::vision {

std::string_view to_string(RowStatus status) noexcept {
  switch (status) {
    case RowStatus::kOk:
      return "ok";
    case RowStatus::kOutsideImage:
      return "outside_image";
    case RowStatus::kNoContrast:
      return "no_contrast";
    case RowStatus::kBadWidth:
      return "bad_width";
    case RowStatus::kAtWindowBorder:
      return "at_window_border";
    case RowStatus::kGlint:
      return "glint";
    case RowStatus::kSecondLine:
      return "second_line";
  }
  return "unknown";
}

LineExtractor::Window LineExtractor::window(int width, double predicted_column) const noexcept {
  Window w{0, width - 1};
  if (predicted_column >= 0.0) {
    const auto c = static_cast<int>(std::lround(predicted_column));
    w.first = std::max(0, c - config_.search_halfwidth_px);
    w.last = std::min(width - 1, c + config_.search_halfwidth_px);
  }
  return w;
}

RowMeasurement LineExtractor::measure_rt(std::span<const std::uint8_t> row,
                                         double predicted_column) const noexcept {
  RowMeasurement m;
  const int width = static_cast<int>(row.size());
  const Window win = window(width, predicted_column);
  const int lo = win.first;
  const int hi = win.last;
  if (hi - lo < 4) {
    m.status = RowStatus::kOutsideImage;
    return m;
  }
  auto px = [&](int u) { return static_cast<double>(row[static_cast<std::size_t>(u)]); };
  const std::uint8_t* p = row.data();

  // Darkest point of a 3-tap smoothed profile, brightest as background reference. In integers
  // (4x the profile: exact, and the same first minimum as in doubles), the profile first and
  // then its extremes: three loops a compiler vectorises instead of one it cannot.
  constexpr int kMaxProfile = 4096;
  std::array<std::int32_t, kMaxProfile> profile;  // NOLINT(cppcoreguidelines-pro-type-member-init)
  const int n_prof = std::min(hi - lo - 1, kMaxProfile);
  for (int i = 0; i < n_prof; ++i) {
    const int u = lo + 1 + i;
    profile[static_cast<std::size_t>(i)] = p[u - 1] + 2 * p[u] + p[u + 1];
  }
  int s_min = 1 << 30;
  int s_max = -1;
  for (int i = 0; i < n_prof; ++i) {
    s_min = std::min(s_min, profile[static_cast<std::size_t>(i)]);
    s_max = std::max(s_max, profile[static_cast<std::size_t>(i)]);
  }
  int u_min = lo + 1;
  for (int i = 0; i < n_prof; ++i) {
    if (profile[static_cast<std::size_t>(i)] == s_min) {
      u_min = lo + 1 + i;
      break;
    }
  }
  const double v_min = s_min * 0.25;
  const double v_max = s_max * 0.25;
  // Background: first the brightest (smoothed) level, then the means of the pixels outside the
  // dark run found with it, left and right of it, so that a wide run cannot pull the estimate
  // down and uneven light (vignetting, a lamp to one side) is a straight line between the two
  // sides, not a level: a level would weight one margin of the run brighter than the other and
  // pull the centroid (0.04 px at 0.2 grey levels per pixel).
  double background = v_max;
  double slope = 0.0;  // grey levels per pixel, about u_min
  double xl = 0.0;
  double xr = 0.0;
  int ul = u_min;  // the first pixels at or above the half level left and right of the run
  int ur = u_min;
  for (int pass = 0; pass < 2; ++pass) {
    m.contrast = background - v_min;
    if (m.contrast < config_.min_contrast) {
      m.status = RowStatus::kNoContrast;
      return m;
    }
    // Half-level crossings left and right of the minimum, linearly interpolated.
    const double half = background - 0.5 * m.contrast;
    ul = u_min;
    while (ul > lo && px(ul) < half) {
      --ul;
    }
    ur = u_min;
    while (ur < hi && px(ur) < half) {
      ++ur;
    }
    if (px(ul) < half || px(ur) < half) {
      m.status = RowStatus::kAtWindowBorder;
      return m;
    }
    if (ul >= u_min || ur <= u_min || px(ul) <= px(ul + 1) || px(ur) <= px(ur - 1)) {
      m.status = RowStatus::kBadWidth;  // no dark run around the minimum
      return m;
    }
    xl = ul + (px(ul) - half) / (px(ul) - px(ul + 1));
    xr = ur - (px(ur) - half) / (px(ur) - px(ur - 1));
    if (pass == 1) {
      break;
    }
    const double keep_out = config_.edge_margin_px + 2.0;
    // For an integer u: u < t exactly when u < ceil(t), u > t when u > floor(t). The pixels
    // left of the run plus margin, then those right of it (integers: the same sum).
    const double left = xl - keep_out;
    const double right = xr + keep_out;
    const int left_end = left > hi ? hi + 1 : std::max(lo, static_cast<int>(std::ceil(left)));
    const int right_begin =
        right < lo ? lo : std::min(hi + 1, static_cast<int>(std::floor(right)) + 1);
    int sum_l = 0;
    int sum_r = 0;
    for (int u = lo; u < left_end; ++u) {
      sum_l += p[u];
    }
    const int r_begin = std::max(right_begin, left_end);
    for (int u = r_begin; u <= hi; ++u) {
      sum_r += p[u];
    }
    const int n_l = left_end - lo;
    const int n_r = hi + 1 - r_begin;
    if (n_l + n_r < 4) {
      break;
    }
    if (n_l >= 2 && n_r >= 2) {
      // Each side's mean at its pixels' mean column: the line through the two.
      const double b_l = static_cast<double>(sum_l) / n_l;
      const double b_r = static_cast<double>(sum_r) / n_r;
      const double u_l = 0.5 * (lo + left_end - 1);
      const double u_r = 0.5 * (r_begin + hi);
      slope = (b_r - b_l) / (u_r - u_l);
      background = b_l + slope * (u_min - u_l);
    } else {
      background = static_cast<double>(sum_l + sum_r) / (n_l + n_r);
    }
  }
  // What would put the centroid on something else or pull it: a glint anywhere in the window
  // (it lifts a side's mean, or splits the run), a second dark run (a crossing cable, or the
  // other part of a run a glint split). Judged against the background line; a blurred edge
  // rises monotonically beyond its half-level crossing, so any pixel below the half level
  // outside the run belongs to another one.
  const auto ground = [&](int u) { return background + slope * (u - u_min); };
  if (config_.glint_margin > 0.0) {
    for (int u = lo; u <= hi; ++u) {
      if (px(u) > ground(u) + config_.glint_margin) {
        m.status = RowStatus::kGlint;
        return m;
      }
    }
  }
  for (int u = lo; u <= hi && config_.refuse_second_run; ++u) {
    if ((u < ul || u > ur) && px(u) < ground(u) - 0.5 * m.contrast) {
      m.status = RowStatus::kSecondLine;
      return m;
    }
  }
  m.width_px = xr - xl;
  if (!(m.width_px >= config_.min_width_px && m.width_px <= config_.max_width_px)) {
    m.status = RowStatus::kBadWidth;
    return m;
  }
  // Darkness-weighted centroid over the run plus margins; symmetric tails keep it unbiased.
  const auto c_lo = static_cast<int>(std::floor(xl - config_.edge_margin_px));
  const auto c_hi = static_cast<int>(std::ceil(xr + config_.edge_margin_px));
  if (c_lo < lo || c_hi > hi) {
    m.status = RowStatus::kAtWindowBorder;
    return m;
  }
  // Fractional end weights make the window exactly [xl - e, xr + e] wide.
  const double a = xl - config_.edge_margin_px;
  const double b = xr + config_.edge_margin_px;
  double sw = 0.0;
  double swu = 0.0;
  for (int u = c_lo; u <= c_hi; ++u) {
    const double lo_edge = u - 0.5;
    const double hi_edge = u + 0.5;
    // Inside the window a pixel's cover is exactly 1 (the same sum as the general formula).
    const double cover = lo_edge >= a && hi_edge <= b
                             ? 1.0
                             : std::clamp(std::min(hi_edge, b) - std::max(lo_edge, a), 0.0, 1.0);
    const double w = (background + slope * (u - u_min) - px(u)) * cover;
    sw += w;
    swu += w * u;
  }
  if (sw <= 0.0) {
    m.status = RowStatus::kNoContrast;
    return m;
  }
  m.column_px = swu / sw;
  m.status = RowStatus::kOk;
  return m;
}

}  // namespace linetrack::vision
