#include "linetrack/drivers/camera/v4l2_camera.hpp"

#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <optional>
#include <sstream>
#include <thread>

#include "linetrack/drivers/camera/embedded_info.hpp"
#include "linetrack/rt/triple_buffer.hpp"
#include "v4l2_util.hpp"

namespace linetrack::drivers {
namespace {

using v4l2::errno_text;
using v4l2::xioctl;

std::chrono::nanoseconds mono_now() noexcept {
  timespec t{};
  clock_gettime(CLOCK_MONOTONIC, &t);
  return std::chrono::seconds(t.tv_sec) + std::chrono::nanoseconds(t.tv_nsec);
}

struct Frame {
  std::vector<std::uint8_t> pixels;
  FrameInfo info;
};

std::chrono::nanoseconds ns_of(double s) {
  return std::chrono::nanoseconds(static_cast<std::int64_t>(std::llround(s * 1e9)));
}

}  // namespace

struct V4l2Camera::Impl {
  V4l2CameraConfig config;
  int fd = -1;
  std::uint32_t fourcc = 0;
  std::uint32_t stride = 0;
  std::uint32_t image_bytes = 0;
  std::string description;
  std::vector<v4l2::MappedBuffer> buffers;
  rt::TripleBuffer<Frame> frames;
  std::atomic<bool> stop{true};
  bool streaming = false;
  std::thread capture;
  // Slot 0 of the trigger grid frames are tied on: set at start, re-based by the loop's first
  // cycle when its executive started on a later slot (set_epoch_rt).
  std::atomic<std::int64_t> epoch_ns{0};
  std::chrono::nanoseconds period{std::chrono::milliseconds(20)};
  // Capture thread's state.
  bool have_sequence = false;
  std::uint32_t last_sequence = 0;
  bool have_counter = false;
  std::uint32_t last_counter = 0;
  std::atomic<std::uint64_t> n_frames{0}, n_incomplete{0}, n_dropped{0}, n_repeated{0},
      n_overwritten{0}, n_late{0}, n_skipped{0}, n_unstamped{0}, n_stamp_rejected{0};
  std::atomic<std::int64_t> max_stamp_error_ns{0}, sum_stamp_error_ns{0};

  [[nodiscard]] std::string where() const { return "V4L2 device '" + config.device + "'"; }

  void set_control(std::uint32_t id, std::int32_t value, const std::string& what) const {
    v4l2_queryctrl q{};
    q.id = id;
    if (xioctl(fd, VIDIOC_QUERYCTRL, &q) != 0 || (q.flags & V4L2_CTRL_FLAG_DISABLED) != 0U) {
      throw CameraError(where() + ": " + what + ": the device has no control 0x" + [&] {
        std::ostringstream h;
        h << std::hex << id;
        return h.str();
      }());
    }
    if (value < q.minimum || value > q.maximum) {
      throw CameraError(where() + ": " + what + " ('" + reinterpret_cast<const char*>(q.name) +
                        "') = " + std::to_string(value) + " is outside [" +
                        std::to_string(q.minimum) + ", " + std::to_string(q.maximum) + "]");
    }
    v4l2_control c{};
    c.id = id;
    c.value = value;
    if (xioctl(fd, VIDIOC_S_CTRL, &c) != 0) {
      throw CameraError(where() + ": " + what + " ('" + reinterpret_cast<const char*>(q.name) +
                        "') = " + std::to_string(value) + ": " + errno_text());
    }
  }

  void capture_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-cam");
    if (config.priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort
    }
    pollfd p{fd, POLLIN, 0};
    while (!stop.load(std::memory_order_relaxed)) {
      const int r = poll(&p, 1, 100);
      if (r <= 0) {
        continue;  // timeout (the counters and the loop's missing-frame rule tell) or EINTR
      }
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      if (xioctl(fd, VIDIOC_DQBUF, &b) != 0) {
        continue;
      }
      handle(b);
      (void)xioctl(fd, VIDIOC_QBUF, &b);
    }
  }

  void handle(const v4l2_buffer& b) {
    const std::chrono::nanoseconds now = mono_now();
    // Signed: a sequence that repeats or restarts (seen on vivid under TCG) is no gap, and
    // must not wrap to four billion dropped frames.
    const std::int64_t gap =
        static_cast<std::int64_t>(b.sequence) - static_cast<std::int64_t>(last_sequence) - 1;
    if (have_sequence && gap > 0) {
      n_dropped += static_cast<std::uint64_t>(gap);  // the driver had no buffer for them
    }
    have_sequence = true;
    last_sequence = b.sequence;
    if ((b.flags & V4L2_BUF_FLAG_ERROR) != 0U || b.bytesused < image_bytes ||
        b.index >= buffers.size()) {
      ++n_incomplete;
      return;
    }
    const auto* src = static_cast<const std::uint8_t*>(buffers[b.index].data);
    std::optional<EmbeddedInfo> info;
    if (config.embedded_info) {
      std::array<std::uint8_t, kEmbeddedInfoPixels> row0{};
      for (std::size_t i = 0; i < kEmbeddedInfoPixels; ++i) {
        row0[i] = fourcc == V4L2_PIX_FMT_YUYV ? src[2 * i] : src[i];
      }
      info = read_embedded_info(row0);
      if (!info) {
        // Without the information: before the camera's first frame (an output's start-up
        // fill), ignored; after it, not a frame of the camera we expect.
        n_incomplete += have_counter ? 1 : 0;
        return;
      }
      if (have_counter && info->counter <= last_counter) {
        ++n_repeated;  // the same exposure again (or an older one): never handed on twice
        return;
      }
      if (have_counter) {
        n_skipped += info->counter - last_counter - 1U;  // exposed, never captured
      }
      have_counter = true;
      last_counter = info->counter;
    }
    const bool monotonic =
        (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
    const std::chrono::nanoseconds stamp = monotonic
                                               ? std::chrono::seconds(b.timestamp.tv_sec) +
                                                     std::chrono::microseconds(b.timestamp.tv_usec)
                                               : now;
    if (!monotonic && !info) {
      ++n_unstamped;
    }
    const bool soe = (b.flags & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) == V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
    const std::chrono::nanoseconds exposure_start =
        info               ? std::chrono::nanoseconds(static_cast<std::int64_t>(info->exposure_ns))
        : soe && monotonic ? stamp
                           : stamp - config.readout - ns_of(config.exposure_s);
    std::chrono::nanoseconds trigger = exposure_start - config.stamp_delay;
    if (config.tie_to_grid) {
      // The one trigger of the grid within max_stamp_error of the stamp, or none (eq. of the
      // gate in the header: a window of at most a quarter period holds at most one trigger).
      const std::chrono::nanoseconds epoch(epoch_ns.load(std::memory_order_acquire));
      const std::chrono::nanoseconds t =
          exposure_start - config.stamp_delay - epoch - config.trigger_offset;
      const std::int64_t k = t.count() < 0 ? -1 : (t + period / 2) / period;
      const std::chrono::nanoseconds error = t - k * period;
      if (k < 0 || std::chrono::abs(error) > config.max_stamp_error) {
        ++n_stamp_rejected;
        return;
      }
      trigger = epoch + k * period + config.trigger_offset;
      const std::int64_t e = std::chrono::abs(error).count();
      sum_stamp_error_ns.fetch_add(e, std::memory_order_relaxed);
      if (e > max_stamp_error_ns.load(std::memory_order_relaxed)) {
        max_stamp_error_ns.store(e, std::memory_order_relaxed);  // one writer
      }
    }
    Frame& f = frames.back();
    const auto w = static_cast<std::size_t>(config.width);
    for (std::size_t r = 0; r < static_cast<std::size_t>(config.height); ++r) {
      const std::uint8_t* row = src + r * stride;
      std::uint8_t* out = f.pixels.data() + r * w;
      if (fourcc == V4L2_PIX_FMT_YUYV) {
        for (std::size_t c = 0; c < w; ++c) {
          out[c] = row[2 * c];
        }
      } else {
        std::copy_n(row, w, out);
      }
    }
    f.info.frame_id = info ? info->counter : b.sequence;
    f.info.width = config.width;
    f.info.height = config.height;
    f.info.device_stamp = info ? info->exposure_ns : static_cast<std::uint64_t>(stamp.count());
    f.info.host_stamp = now;
    f.info.device_mono = monotonic || info ? exposure_start : std::chrono::nanoseconds(0);
    f.info.trigger_stamp = trigger;
    if (now - f.info.trigger_stamp > period) {
      ++n_late;
    }
    ++n_frames;
    if (frames.publish()) {
      ++n_overwritten;
    }
  }
};

V4l2Camera::V4l2Camera(const V4l2CameraConfig& config) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.config = config;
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
    if ((caps & V4L2_CAP_VIDEO_CAPTURE) == 0U) {
      throw CameraError(m.where() + " ('" + reinterpret_cast<const char*>(cap.card) +
                        "'): not a single-planar video capture device");
    }
    if ((caps & V4L2_CAP_STREAMING) == 0U) {
      throw CameraError(m.where() + ": no streaming I/O");
    }
    const std::string timings = v4l2::set_dv_timings(m.fd, m.where(), false, config.width,
                                                     config.height, config.frame_rate_hz);
    m.fourcc = v4l2::fourcc_of(config.pixel_format);
    if (m.fourcc != V4L2_PIX_FMT_GREY && m.fourcc != V4L2_PIX_FMT_YUYV) {
      throw CameraError(m.where() + ": pixel format '" + config.pixel_format +
                        "' is not one linetrack reads (GREY, YUYV)");
    }
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<std::uint32_t>(config.width);
    fmt.fmt.pix.height = static_cast<std::uint32_t>(config.height);
    fmt.fmt.pix.pixelformat = m.fourcc;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(m.fd, VIDIOC_S_FMT, &fmt) != 0 || fmt.fmt.pix.pixelformat != m.fourcc ||
        static_cast<int>(fmt.fmt.pix.width) != config.width ||
        static_cast<int>(fmt.fmt.pix.height) != config.height ||
        (fmt.fmt.pix.field != V4L2_FIELD_NONE && fmt.fmt.pix.field != V4L2_FIELD_ANY)) {
      throw CameraError(
          m.where() + ": cannot capture " + config.pixel_format + " " +
          std::to_string(config.width) + "x" + std::to_string(config.height) +
          " progressive (it offers " + fourcc_name(fmt.fmt.pix.pixelformat) + " " +
          std::to_string(fmt.fmt.pix.width) + "x" + std::to_string(fmt.fmt.pix.height) +
          "; formats: " + v4l2::offered_formats(m.fd, V4L2_BUF_TYPE_VIDEO_CAPTURE) + ")");
    }
    const std::uint32_t bpp = m.fourcc == V4L2_PIX_FMT_YUYV ? 2U : 1U;
    m.stride = std::max(fmt.fmt.pix.bytesperline, fmt.fmt.pix.width * bpp);
    m.image_bytes = m.stride * (fmt.fmt.pix.height - 1U) + fmt.fmt.pix.width * bpp;
    if (config.set_exposure) {
      // V4L2_CID_EXPOSURE_ABSOLUTE is in units of 100 us.
      m.set_control(V4L2_CID_EXPOSURE_ABSOLUTE,
                    static_cast<std::int32_t>(std::lround(config.exposure_s * 1e4)), "exposure");
    }
    if (config.gain >= 0.0) {
      m.set_control(V4L2_CID_GAIN, static_cast<std::int32_t>(std::lround(config.gain)), "gain");
    }
    for (const auto& [id, value] : config.controls) {
      m.set_control(id, value, "control");
    }
    m.buffers = v4l2::map_buffers(m.fd, config.device, V4L2_BUF_TYPE_VIDEO_CAPTURE,
                                  std::max<std::size_t>(config.buffers, 2));
    for (Frame& f : m.frames.slots()) {
      f.pixels.assign(
          static_cast<std::size_t>(config.width) * static_cast<std::size_t>(config.height), 0);
    }
    std::ostringstream d;
    d << fourcc_name(m.fourcc) << " " << config.width << "x" << config.height << ", stride "
      << m.stride << ", " << m.buffers.size() << " mmap buffers"
      << (timings.empty() ? "" : ", " + timings);
    m.description = d.str();
  } catch (...) {
    v4l2::unmap_buffers(m.buffers);
    close(m.fd);
    throw;
  }
}

V4l2Camera::~V4l2Camera() {
  stop();
  v4l2::unmap_buffers(impl_->buffers);
  close(impl_->fd);
}

void V4l2Camera::set_epoch_rt(std::chrono::nanoseconds epoch) noexcept {
  impl_->epoch_ns.store(epoch.count(), std::memory_order_release);
}

void V4l2Camera::start(std::chrono::nanoseconds epoch, std::chrono::nanoseconds period) {
  stop();
  Impl& m = *impl_;
  m.epoch_ns.store(epoch.count(), std::memory_order_release);
  m.period = period;
  m.have_sequence = false;
  m.have_counter = false;
  for (std::size_t i = 0; i < m.buffers.size(); ++i) {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = static_cast<std::uint32_t>(i);
    if (xioctl(m.fd, VIDIOC_QBUF, &b) != 0) {
      throw CameraError(m.where() + ": QBUF: " + errno_text());
    }
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(m.fd, VIDIOC_STREAMON, &type) != 0) {
    throw CameraError(m.where() + ": STREAMON: " + errno_text());
  }
  m.streaming = true;
  m.stop = false;
  m.capture = std::thread([&m] { m.capture_loop(); });
}

void V4l2Camera::stop() {
  Impl& m = *impl_;
  m.stop = true;
  if (m.capture.joinable()) {
    m.capture.join();
  }
  if (m.streaming) {
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    (void)xioctl(m.fd, VIDIOC_STREAMOFF, &type);  // also dequeues every buffer
    m.streaming = false;
  }
}

DriverStatus V4l2Camera::try_take_frame_rt(FrameInfo& info) noexcept {
  if (!impl_->frames.try_take_rt()) {
    return DriverStatus::kNoData;
  }
  info = impl_->frames.front().info;
  return DriverStatus::kOk;
}

std::span<const std::uint8_t> V4l2Camera::row_rt(int row) noexcept {
  const Frame& f = impl_->frames.front();
  if (row < 0 || row >= f.info.height || f.info.width <= 0) {
    return {};
  }
  const auto w = static_cast<std::size_t>(f.info.width);
  return {f.pixels.data() + static_cast<std::size_t>(row) * w, w};
}

CameraStats V4l2Camera::stats() const noexcept {
  const Impl& m = *impl_;
  CameraStats s;
  s.frames = m.n_frames.load(std::memory_order_relaxed);
  s.incomplete = m.n_incomplete.load(std::memory_order_relaxed);
  s.dropped = m.n_dropped.load(std::memory_order_relaxed);
  s.repeated = m.n_repeated.load(std::memory_order_relaxed);
  s.overwritten = m.n_overwritten.load(std::memory_order_relaxed);
  s.late = m.n_late.load(std::memory_order_relaxed);
  s.skipped = m.n_skipped.load(std::memory_order_relaxed);
  s.unstamped = m.n_unstamped.load(std::memory_order_relaxed);
  s.stamp_rejected = m.n_stamp_rejected.load(std::memory_order_relaxed);
  s.max_stamp_error_ns = m.max_stamp_error_ns.load(std::memory_order_relaxed);
  s.sum_stamp_error_ns = m.sum_stamp_error_ns.load(std::memory_order_relaxed);
  return s;
}

std::string V4l2Camera::description() const { return impl_->description; }

}  // namespace linetrack::drivers
