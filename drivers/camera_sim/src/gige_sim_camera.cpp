#include "linetrack/drivers/sim/gige_sim_camera.hpp"

#include <arv.h>
#include <ifaddrs.h>
#include <net/if.h>
#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <cstring>
#include <stdexcept>

#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/sim/frame_renderer.hpp"

namespace linetrack::drivers::sim {

std::string non_loopback_interfaces_up() {
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) {
    return "(getifaddrs failed)";
  }
  std::string names;
  for (const ifaddrs* i = list; i != nullptr; i = i->ifa_next) {
    if ((i->ifa_flags & IFF_UP) != 0U && (i->ifa_flags & IFF_LOOPBACK) == 0U &&
        names.find(i->ifa_name) == std::string::npos) {
      names += (names.empty() ? "" : ", ") + std::string(i->ifa_name);
    }
  }
  freeifaddrs(list);
  return names;
}

struct GigeSimCamera::Impl {
  Impl(SimCell& cell, const GigeSimCameraConfig& c) : config(c), renderer(cell) {}
  GigeSimCameraConfig config;
  FrameRenderer renderer;
  ArvGvFakeCamera* gv = nullptr;
  std::atomic<std::uint64_t> frames{0};
  std::atomic<std::uint64_t> blank{0};
  std::atomic<std::int64_t> delay_sum_ns{0};
  std::atomic<std::int64_t> delay_max_ns{0};
  MonotonicClock clock;
  bool thread_set_up = false;  // the fake camera's thread: named and prioritised once
};

namespace {

// The fake camera's thread, once per triggered frame, right after the trigger reached it: the
// cell's image exposed now. It waits (at most one period) for the arm to move past the
// exposure; the noise is that of the tick whose slot the trigger came in.
void fill(ArvBuffer* buffer, void* data, guint32 /*exposure_us*/, guint32 /*gain*/,
          ArvPixelFormat format) {
  auto* impl = static_cast<GigeSimCamera::Impl*>(data);
  if (!impl->thread_set_up) {
    impl->thread_set_up = true;
    (void)pthread_setname_np(pthread_self(), "lt-simcam");
    if (impl->config.priority > 0) {
      sched_param sp{};
      sp.sched_priority = impl->config.priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort (no root)
    }
  }

  size_t received = 0;  // set only after the fill: the image size is what counts
  auto* p = static_cast<std::uint8_t*>(const_cast<void*>(arv_buffer_get_data(buffer, &received)));
  const int w = arv_buffer_get_image_width(buffer);
  const int h = arv_buffer_get_image_height(buffer);
  if (p == nullptr || format != ARV_PIXEL_FORMAT_MONO_8 || w <= 0 || h <= 0) {
    return;
  }
  const size_t size = static_cast<size_t>(w) * static_cast<size_t>(h);
  const std::chrono::nanoseconds now = impl->clock.now();
  const std::int64_t tick = impl->renderer.tick_at(now, impl->config.trigger_offset);
  const bool whole = w == impl->renderer.width() && h == impl->renderer.height();
  // A camera always delivers an image: without the cell's (wrong ROI, or the exposure never
  // came) it is uniformly dark, and counted.
  if (whole && tick >= 0 &&
      impl->renderer.render(now, static_cast<std::uint64_t>(tick), std::span<std::uint8_t>(p, size),
                            now + impl->renderer.cell_period())) {
    write_frame_tag(std::span<std::uint8_t>(p, static_cast<std::size_t>(w)), tick);
    const std::int64_t delay =
        (now - impl->renderer.slot_trigger(tick, impl->config.trigger_offset)).count();
    impl->delay_sum_ns.fetch_add(delay, std::memory_order_relaxed);
    if (delay > impl->delay_max_ns.load(std::memory_order_relaxed)) {
      impl->delay_max_ns.store(delay, std::memory_order_relaxed);  // one writer: the camera thread
    }
    impl->frames.fetch_add(1, std::memory_order_relaxed);
  } else {
    std::memset(p, 0, size);
    impl->blank.fetch_add(1, std::memory_order_relaxed);
  }
}

}  // namespace

GigeSimCamera::GigeSimCamera(SimCell& cell, const GigeSimCameraConfig& config)
    : impl_(std::make_unique<Impl>(cell, config)) {
  const std::string others = non_loopback_interfaces_up();
  if (!others.empty()) {
    throw std::runtime_error(
        "the simulated GigE Vision camera runs only in a private network namespace with "
        "loopback alone (GigE Vision discovery broadcasts on every interface); up here: " +
        others + " (run it under `unshare -n` after `ip link set lo up`)");
  }
  cell.enable_exposure_feed();
  impl_->gv = arv_gv_fake_camera_new(address(), config.serial.c_str());
  if (impl_->gv == nullptr || !arv_gv_fake_camera_is_running(impl_->gv)) {
    if (impl_->gv != nullptr) {
      g_object_unref(impl_->gv);
    }
    throw std::runtime_error("the simulated GigE Vision camera '" + config.serial +
                             "' did not start on " + address() + " (is loopback up?)");
  }
  ArvFakeCamera* fc = arv_gv_fake_camera_get_fake_camera(impl_->gv);
  arv_fake_camera_set_fill_pattern(fc, fill, impl_.get());
  arv_fake_camera_set_trigger_frequency(fc, 2000.0);  // polls for a software trigger every 0.5 ms
  if (config.lost_ratio > 0.0) {
    g_object_set(impl_->gv, "gvsp-lost-ratio", config.lost_ratio, nullptr);
  }
}

GigeSimCamera::~GigeSimCamera() {
  if (impl_ && impl_->gv != nullptr) {
    g_object_unref(impl_->gv);  // joins the fake camera's thread
  }
}

GigeSimCameraStats GigeSimCamera::stats() const noexcept {
  GigeSimCameraStats s;
  s.frames = impl_->frames.load(std::memory_order_relaxed);
  s.blank = impl_->blank.load(std::memory_order_relaxed);
  if (s.frames > 0) {
    s.trigger_delay_mean = std::chrono::nanoseconds(
        impl_->delay_sum_ns.load(std::memory_order_relaxed) / static_cast<std::int64_t>(s.frames));
  }
  s.trigger_delay_max =
      std::chrono::nanoseconds(impl_->delay_max_ns.load(std::memory_order_relaxed));
  return s;
}

}  // namespace linetrack::drivers::sim
