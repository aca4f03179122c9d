#include "gpio_sim_pins.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "linetrack/drivers/camera/aravis_camera.hpp"  // CameraError
#include "linetrack/drivers/clock.hpp"

namespace linetrack::drivers::sim {

namespace {

bool write_text(const std::string& path, const char* text) noexcept {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) {
    return false;
  }
  const auto n = static_cast<ssize_t>(std::strlen(text));
  const bool ok = ::write(fd, text, static_cast<size_t>(n)) == n;
  ::close(fd);
  return ok;
}

std::string line_file(const std::string& dir, int line, const char* leaf) {
  return dir + "/sim_gpio" + std::to_string(line) + "/" + leaf;
}

}  // namespace

GpioSimPins::GpioSimPins(const std::string& who, const std::string& dir, int trigger_line,
                         int strobe_line) {
  const std::string level = line_file(dir, trigger_line, "value");
  level_fd_ = ::open(level.c_str(), O_RDONLY | O_CLOEXEC);
  if (level_fd_ < 0) {
    throw CameraError(who + ": trigger input '" + level +
                      "': cannot open: " + std::strerror(errno));
  }
  if (strobe_line >= 0) {
    strobe_pull_ = line_file(dir, strobe_line, "pull");
    if (!write_text(strobe_pull_, "pull-down")) {
      const std::string why = std::strerror(errno);
      ::close(level_fd_);
      throw CameraError(who + ": strobe output '" + strobe_pull_ + "': " + why);
    }
  }
}

GpioSimPins::~GpioSimPins() { ::close(level_fd_); }

void GpioSimPins::watch(const std::atomic<bool>& stop,
                        const std::function<void(std::chrono::nanoseconds)>& on_rising) const {
  const MonotonicClock clock;
  char prev = '1';  // a line high at start is no edge
  while (!stop.load(std::memory_order_relaxed)) {
    char c = '0';
    if (::pread(level_fd_, &c, 1, 0) != 1) {
      sleep_until_monotonic(clock.now() + std::chrono::milliseconds(1));
      continue;
    }
    const bool rising = c == '1' && prev != '1';
    prev = c;
    if (!rising) {
      sleep_until_monotonic(clock.now() + std::chrono::microseconds(200));
      continue;
    }
    on_rising(clock.now());
  }
}

bool GpioSimPins::strobe(bool high) const noexcept {
  return !strobe_pull_.empty() && write_text(strobe_pull_, high ? "pull-up" : "pull-down");
}

}  // namespace linetrack::drivers::sim
