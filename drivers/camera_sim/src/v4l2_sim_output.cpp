#include "linetrack/drivers/sim/v4l2_sim_output.hpp"

#include <fcntl.h>
#include <pthread.h>
#include <unistd.h>

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "gpio_sim_pins.hpp"
#include "linetrack/drivers/camera/embedded_info.hpp"
#include "linetrack/drivers/camera/frame_tag.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/sim/frame_renderer.hpp"
#include "v4l2_util.hpp"  // the cameras' private helper (drivers/camera/src)

namespace linetrack::drivers::sim {

using v4l2::errno_text;
using v4l2::xioctl;

struct V4l2SimOutput::Impl {
  Impl(SimCell& c, const V4l2SimOutputConfig& k) : cell(c), config(k), renderer(c) {}
  SimCell& cell;
  V4l2SimOutputConfig config;
  FrameRenderer renderer;
  int fd = -1;
  std::uint32_t stride = 0;
  std::uint32_t image_bytes = 0;
  std::vector<v4l2::MappedBuffer> buffers;
  std::vector<std::uint8_t> image;
  std::vector<std::uint32_t> free;  // buffer indices not queued (writer thread's)
  std::atomic<bool> stop{true};
  bool streaming = false;
  std::thread writer;
  std::atomic<std::uint64_t> frames{0}, late{0}, no_buffer{0}, blank{0}, skipped{0}, triggers{0},
      strobes{0};
  // GPIO mode: the trigger input and strobe output (sysfs, opened at start).
  std::unique_ptr<GpioSimPins> pins;
  std::uint32_t counter = 0;  // the camera's exposures since start (writer thread's)

  [[nodiscard]] std::string where() const { return "V4L2 output '" + config.device + "'"; }

  bool queue(std::uint32_t index) {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = index;
    b.bytesused = image_bytes;
    b.field = V4L2_FIELD_NONE;
    return xioctl(fd, VIDIOC_QBUF, &b) == 0;
  }

  void copy_into(std::uint32_t index) {
    auto* dst = static_cast<std::uint8_t*>(buffers[index].data);
    const auto w = static_cast<std::size_t>(renderer.width());
    for (std::size_t r = 0; r < static_cast<std::size_t>(renderer.height()); ++r) {
      std::copy_n(image.data() + r * w, w, dst + r * stride);
    }
  }

  /// Until the cell's epoch is set (the loop's first cycle) or the output stops.
  void wait_for_epoch() const {
    const MonotonicClock clock;
    while (!stop.load(std::memory_order_relaxed) && cell.epoch_any_thread().count() == 0) {
      sleep_until_monotonic(clock.now() + std::chrono::milliseconds(1));
    }
  }

  void set_priority() const {
    if (config.priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort
    }
  }

  /// Exposes one frame at @p exposure for the trigger of @p tick (truth) and queues it.
  void expose(std::chrono::nanoseconds exposure, std::int64_t tick, std::chrono::nanoseconds now) {
    const std::chrono::nanoseconds period = cell.config().period;
    const std::uint32_t n = counter++;
    // Take back what the device has shown.
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    b.memory = V4L2_MEMORY_MMAP;
    while (xioctl(fd, VIDIOC_DQBUF, &b) == 0) {
      free.push_back(b.index);
    }
    if (free.empty()) {
      ++no_buffer;
    } else if (renderer.render(exposure,
                               static_cast<std::uint64_t>(std::max<std::int64_t>(tick, 0)), image,
                               std::max(now, exposure) + period)) {
      const std::chrono::nanoseconds stamped = exposure + config.stamp_shift_slots * period;
      write_embedded_info(image, EmbeddedInfo{n, static_cast<std::uint64_t>(stamped.count())});
      write_frame_tag(image, tick);
      const std::uint32_t index = free.back();
      copy_into(index);
      if (queue(index)) {
        free.pop_back();
        ++frames;
      }
    } else {
      ++blank;
    }
  }

  /// A camera in timed mode: exposes at every trigger instant of the loop's grid.
  void timer_loop() {
    MonotonicClock clock;
    for (std::int64_t k = 0; !stop.load(std::memory_order_relaxed);) {
      const std::chrono::nanoseconds at = renderer.slot_trigger(k, config.trigger_offset);
      sleep_until_monotonic(at);
      const std::chrono::nanoseconds now = clock.now();
      if (std::binary_search(config.skip_ticks.begin(), config.skip_ticks.end(), k)) {
        ++skipped;
      } else {
        expose(now, k, now);  // the camera's timer fired now: it exposes now
      }
      const std::int64_t next = renderer.tick_at(clock.now(), config.trigger_offset) + 1;
      if (next > k + 1) {
        late += static_cast<std::uint64_t>(next - k - 1);
      }
      k = std::max(k + 1, next);
    }
  }

  // GPIO mode: the trigger input (watcher thread) hands each exposure to the writer thread,
  // as a camera's trigger input works beside its readout; a few pending at most.
  struct Exposure {
    std::chrono::nanoseconds at{0};
    std::int64_t tick = -1;
  };
  std::mutex pending_mutex;
  std::condition_variable pending_cv;
  std::deque<Exposure> pending;
  std::thread watcher;

  /// The trigger input: on each rising level of the line, an exposure strobe_delay later,
  /// answered with the strobe when wired.
  void watch_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-v4l2trig");
    set_priority();
    wait_for_epoch();
    pins->watch(stop, [this](std::chrono::nanoseconds seen) { on_trigger(seen); });
  }

  void on_trigger(std::chrono::nanoseconds seen) {
    ++triggers;
    // Truth for evaluation only: the slot whose pulse this is (pulses fire in their slot).
    const std::int64_t tick = renderer.tick_at(seen, config.trigger_offset);
    if (std::binary_search(config.skip_ticks.begin(), config.skip_ticks.end(), tick)) {
      ++skipped;  // the camera missed this trigger: no exposure, no strobe
      return;
    }
    const std::chrono::nanoseconds exposure = seen + config.strobe_delay;
    if (pins->has_strobe()) {
      sleep_until_monotonic(exposure);
      if (pins->strobe(true)) {
        ++strobes;
      }
    }
    {
      const std::lock_guard<std::mutex> lock(pending_mutex);
      if (pending.size() >= 4) {
        pending.pop_front();
        ++no_buffer;  // the writer is that far behind: the oldest exposure is lost
      }
      pending.push_back(Exposure{exposure, tick});
    }
    pending_cv.notify_one();
    if (pins->has_strobe()) {
      sleep_until_monotonic(exposure + config.strobe_width);
      (void)pins->strobe(false);
    }
  }

  /// The camera's readout: renders and writes each exposure the trigger input started.
  void gpio_loop() {
    MonotonicClock clock;
    while (!stop.load(std::memory_order_relaxed)) {
      Exposure e;
      {
        std::unique_lock<std::mutex> lock(pending_mutex);
        pending_cv.wait_for(lock, std::chrono::milliseconds(50),
                            [this] { return !pending.empty(); });
        if (pending.empty()) {
          continue;
        }
        e = pending.front();
        pending.pop_front();
      }
      expose(e.at, e.tick, clock.now());
    }
  }

  void write_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-v4l2out");
    set_priority();
    wait_for_epoch();
    if (pins) {
      gpio_loop();
    } else {
      timer_loop();
    }
  }
};

V4l2SimOutput::V4l2SimOutput(SimCell& cell, const V4l2SimOutputConfig& config)
    : impl_(std::make_unique<Impl>(cell, config)) {
  Impl& m = *impl_;
  const int w = m.renderer.width();
  const int h = m.renderer.height();
  m.fd = open(config.device.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (m.fd < 0) {
    throw CameraError(m.where() + ": cannot open: " + errno_text());
  }
  try {
    v4l2_capability cap{};
    if (xioctl(m.fd, VIDIOC_QUERYCAP, &cap) != 0) {
      throw CameraError(m.where() + ": not a V4L2 device: " + errno_text());
    }
    const std::uint32_t caps =
        (cap.capabilities & V4L2_CAP_DEVICE_CAPS) != 0U ? cap.device_caps : cap.capabilities;
    if ((caps & V4L2_CAP_VIDEO_OUTPUT) == 0U || (caps & V4L2_CAP_STREAMING) == 0U) {
      throw CameraError(m.where() + ": not a streaming video output device");
    }
    (void)v4l2::set_dv_timings(m.fd, m.where(), true, w, h, config.frame_rate_hz);
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    fmt.fmt.pix.width = static_cast<std::uint32_t>(w);
    fmt.fmt.pix.height = static_cast<std::uint32_t>(h);
    fmt.fmt.pix.pixelformat = V4L2_PIX_FMT_GREY;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(m.fd, VIDIOC_S_FMT, &fmt) != 0 || fmt.fmt.pix.pixelformat != V4L2_PIX_FMT_GREY ||
        static_cast<int>(fmt.fmt.pix.width) != w || static_cast<int>(fmt.fmt.pix.height) != h) {
      throw CameraError(
          m.where() + ": cannot output GREY " + std::to_string(w) + "x" + std::to_string(h) +
          " (formats: " + v4l2::offered_formats(m.fd, V4L2_BUF_TYPE_VIDEO_OUTPUT) + ")");
    }
    m.stride = std::max(fmt.fmt.pix.bytesperline, fmt.fmt.pix.width);
    m.image_bytes = std::max(fmt.fmt.pix.sizeimage, m.stride * fmt.fmt.pix.height);
    m.buffers = v4l2::map_buffers(m.fd, config.device, V4L2_BUF_TYPE_VIDEO_OUTPUT,
                                  std::max<std::size_t>(config.buffers, 2));
    m.image.assign(static_cast<std::size_t>(w) * static_cast<std::size_t>(h), 0);
  } catch (...) {
    v4l2::unmap_buffers(m.buffers);
    close(m.fd);
    throw;
  }
  cell.enable_exposure_feed();
}

V4l2SimOutput::~V4l2SimOutput() {
  stop();
  v4l2::unmap_buffers(impl_->buffers);
  close(impl_->fd);
}

void V4l2SimOutput::start() {
  stop();
  Impl& m = *impl_;
  m.counter = 0;
  if (!m.config.gpio_sim_dir.empty()) {
    m.pins = std::make_unique<GpioSimPins>(m.where(), m.config.gpio_sim_dir, m.config.trigger_line,
                                           m.config.strobe_line);
  }
  // Every buffer starts queued with a plain frame (no embedded information): the output streams
  // from the start, the capture side ignores such frames before the camera's first.
  m.free.clear();
  std::fill(m.image.begin(), m.image.end(), 128);
  for (std::uint32_t i = 0; i < m.buffers.size(); ++i) {
    m.copy_into(i);
    if (!m.queue(i)) {
      throw CameraError(m.where() + ": QBUF: " + errno_text());
    }
  }
  int type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
  if (xioctl(m.fd, VIDIOC_STREAMON, &type) != 0) {
    throw CameraError(m.where() + ": STREAMON: " + errno_text());
  }
  m.streaming = true;
  m.stop = false;
  m.writer = std::thread([&m] { m.write_loop(); });
  if (m.pins) {
    m.watcher = std::thread([&m] { m.watch_loop(); });
  }
}

void V4l2SimOutput::stop() {
  Impl& m = *impl_;
  m.stop = true;
  if (m.watcher.joinable()) {
    m.watcher.join();
  }
  if (m.writer.joinable()) {
    m.writer.join();
  }
  m.pending.clear();
  if (m.streaming) {
    int type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    (void)xioctl(m.fd, VIDIOC_STREAMOFF, &type);
    m.streaming = false;
  }
  m.pins.reset();
}

V4l2SimOutputStats V4l2SimOutput::stats() const noexcept {
  const Impl& m = *impl_;
  return {m.frames.load(std::memory_order_relaxed),    m.late.load(std::memory_order_relaxed),
          m.no_buffer.load(std::memory_order_relaxed), m.blank.load(std::memory_order_relaxed),
          m.skipped.load(std::memory_order_relaxed),   m.triggers.load(std::memory_order_relaxed),
          m.strobes.load(std::memory_order_relaxed)};
}

}  // namespace linetrack::drivers::sim
