#include "linetrack/drivers/sim/v4l2_sim_output.hpp"

#include <fcntl.h>
#include <pthread.h>
#include <unistd.h>

#include <algorithm>
#include <thread>
#include <vector>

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
  std::atomic<std::uint64_t> frames{0}, late{0}, no_buffer{0}, blank{0}, skipped{0};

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

  void write_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-v4l2out");
    if (config.priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort
    }
    MonotonicClock clock;
    while (!stop.load(std::memory_order_relaxed) && cell.epoch_any_thread().count() == 0) {
      sleep_until_monotonic(clock.now() + std::chrono::milliseconds(1));
    }
    const std::chrono::nanoseconds period = cell.config().period;
    for (std::int64_t k = 0; !stop.load(std::memory_order_relaxed);) {
      const std::chrono::nanoseconds at = renderer.slot_trigger(k, config.trigger_offset);
      sleep_until_monotonic(at);
      const std::chrono::nanoseconds now = clock.now();
      // Take back what the device has shown.
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
      b.memory = V4L2_MEMORY_MMAP;
      while (xioctl(fd, VIDIOC_DQBUF, &b) == 0) {
        free.push_back(b.index);
      }
      if (std::binary_search(config.skip_ticks.begin(), config.skip_ticks.end(), k)) {
        ++skipped;
      } else if (free.empty()) {
        ++no_buffer;
      } else if (renderer.render(now, static_cast<std::uint64_t>(k), image, now + period)) {
        write_frame_tag(image, k);
        const std::uint32_t index = free.back();
        copy_into(index);
        if (queue(index)) {
          free.pop_back();
          ++frames;
        }
      } else {
        ++blank;
      }
      const std::int64_t next = renderer.tick_at(clock.now(), config.trigger_offset) + 1;
      if (next > k + 1) {
        late += static_cast<std::uint64_t>(next - k - 1);
      }
      k = std::max(k + 1, next);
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
  // Every buffer starts queued with a plain frame (no tag): the output streams from the start,
  // the capture side ignores untagged frames before the first tagged one.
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
}

void V4l2SimOutput::stop() {
  Impl& m = *impl_;
  m.stop = true;
  if (m.writer.joinable()) {
    m.writer.join();
  }
  if (m.streaming) {
    int type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    (void)xioctl(m.fd, VIDIOC_STREAMOFF, &type);
    m.streaming = false;
  }
}

V4l2SimOutputStats V4l2SimOutput::stats() const noexcept {
  const Impl& m = *impl_;
  return {m.frames.load(std::memory_order_relaxed), m.late.load(std::memory_order_relaxed),
          m.no_buffer.load(std::memory_order_relaxed), m.blank.load(std::memory_order_relaxed),
          m.skipped.load(std::memory_order_relaxed)};
}

}  // namespace linetrack::drivers::sim
