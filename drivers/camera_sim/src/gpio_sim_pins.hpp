#pragma once
// A served camera's trigger input and strobe output on gpio-sim lines, through the chip's sysfs
// directory (/sys/devices/platform/<dev_name>/<chip_name>): the trigger line's level is what the
// wire from the loop's GPIO trigger carries (read as a camera's input sees it), the strobe
// line's simulated pull is what the camera's strobe output drives (the loop's trigger reads its
// edges as exposure stamps). Shared by the V4L2 output and the fake GigE Vision camera. Not RT:
// the emulated camera's own threads.
#include <atomic>
#include <chrono>
#include <functional>
#include <string>

namespace linetrack::drivers::sim {

class GpioSimPins {
 public:
  /// Opens <dir>/sim_gpio<trigger_line>/value and, with @p strobe_line >= 0, drives
  /// <dir>/sim_gpio<strobe_line>/pull low. Throws CameraError naming @p who and the file.
  GpioSimPins(const std::string& who, const std::string& dir, int trigger_line, int strobe_line);
  ~GpioSimPins();
  GpioSimPins(const GpioSimPins&) = delete;
  GpioSimPins& operator=(const GpioSimPins&) = delete;

  /// Polls the trigger line's level until @p stop and calls @p on_rising with the instant
  /// (CLOCK_MONOTONIC) each rising level was seen; a line already high at the first read is no
  /// edge. Polls every 200 us (what a gpio-sim line offers user space without the chip's own
  /// interrupt: the loop's trigger holds the line through trigger.pulse_width_s).
  void watch(const std::atomic<bool>& stop,
             const std::function<void(std::chrono::nanoseconds)>& on_rising) const;
  [[nodiscard]] bool has_strobe() const noexcept { return !strobe_pull_.empty(); }
  /// Drives the strobe line high or low; false when it cannot (or none is wired).
  bool strobe(bool high) const noexcept;

 private:
  int level_fd_ = -1;
  std::string strobe_pull_;
};

}  // namespace linetrack::drivers::sim
