#pragma once
/// @file
/// A progress line for long commands (experiment table1, identify, replay of a long file): on
/// stderr, redrawn in place at most a few times a second, and only when stderr is a terminal:
/// nothing at all in a pipe, a log or CI. Not RT (an ordinary thread's commands).

#include <chrono>
#include <string>

namespace linetrack::firmware {

class Progress {
 public:
  /// @p label starts the line ("replay run.mcap"). Shown iff stderr is a terminal, unless
  /// @p enabled says otherwise (tests).
  explicit Progress(std::string label);
  Progress(std::string label, bool enabled);
  ~Progress();  ///< clears the line
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  /// @p done of @p total (total 0: unknown), and a short detail ("2.1 GB of 3.0 GB").
  void update(double done, double total, const std::string& detail = {});
  [[nodiscard]] bool enabled() const noexcept { return enabled_; }
  /// Lines drawn so far (tests).
  [[nodiscard]] int drawn() const noexcept { return drawn_; }

 private:
  std::string label_;
  bool enabled_;
  int drawn_ = 0;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_{};
};

}  // namespace linetrack::firmware
