#include "linetrack/drivers/sim/gige_sim_camera.hpp"

#include <arv.h>
#include <ifaddrs.h>
#include <net/if.h>
#include <pthread.h>
#include <sched.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <mutex>
#include <stdexcept>
#include <string_view>
#include <thread>

#include "gpio_sim_pins.hpp"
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
  Impl(SimCell& c, const GigeSimCameraConfig& k) : cell(c), config(k), renderer(c) {}
  SimCell& cell;
  GigeSimCameraConfig config;
  FrameRenderer renderer;
  ArvGvFakeCamera* gv = nullptr;
  ArvFakeCamera* fake = nullptr;
  std::atomic<std::uint64_t> frames{0};
  std::atomic<std::uint64_t> blank{0};
  // Wired trigger input (gpio_sim_dir): the input thread exposes on each edge (the strobe,
  // the instant) and queues the exposure; the fake camera's thread reads it out (the fill), as
  // a camera's sensor and readout work side by side. A few pending at most.
  struct Exposure {
    std::chrono::nanoseconds at{0};
    std::int64_t tick = -1;  // truth: the slot of the edge
  };
  std::unique_ptr<GpioSimPins> pins;
  std::thread watcher;
  std::atomic<bool> stop{false};
  std::mutex pending_mutex;
  std::deque<Exposure> pending;
  std::atomic<std::uint64_t> triggers{0};
  std::atomic<std::uint64_t> strobes{0};
  std::atomic<std::uint64_t> missed{0};
  std::atomic<std::int64_t> delay_sum_ns{0};
  std::atomic<std::int64_t> delay_max_ns{0};
  std::atomic<std::int64_t> readout_sum_ns{0};
  std::atomic<std::int64_t> readout_max_ns{0};
  MonotonicClock clock;
  bool thread_set_up = false;  // the fake camera's thread: named and prioritised once

  void set_priority() const {
    if (config.priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort (no root)
    }
  }

  /// The trigger input's thread: waits for the cell's epoch (the loop's first cycle), then
  /// fires the camera's internal trigger strobe_delay after each rising level of the line.
  void watch_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-gigetrig");
    set_priority();
    while (!stop.load(std::memory_order_relaxed) && cell.epoch_any_thread().count() == 0) {
      sleep_until_monotonic(clock.now() + std::chrono::milliseconds(1));
    }
    pins->watch(stop, [this](std::chrono::nanoseconds seen) { on_edge(seen); });
  }

  void on_edge(std::chrono::nanoseconds seen) {
    triggers.fetch_add(1, std::memory_order_relaxed);
    // Truth for evaluation only: the slot whose pulse this is (pulses fire in their slot).
    const std::int64_t tick = renderer.tick_at(seen, config.trigger_offset);
    const std::chrono::nanoseconds exposure = seen + config.strobe_delay;
    sleep_until_monotonic(exposure);
    if (pins->strobe(true)) {
      strobes.fetch_add(1, std::memory_order_relaxed);
    }
    {
      const std::lock_guard<std::mutex> lock(pending_mutex);
      if (pending.size() >= 2) {
        pending.pop_front();
        missed.fetch_add(1, std::memory_order_relaxed);  // the readout is that far behind
      }
      pending.push_back(Exposure{exposure, tick});
    }
    // The readout starts when the fake camera's thread takes its internal trigger (it polls
    // every 0.5 ms in trigger mode with the line: the register value of Line1).
    arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_TRIGGER_SOFTWARE, 1);
    if (pins->has_strobe()) {
      sleep_until_monotonic(exposure + config.strobe_width);
      (void)pins->strobe(false);
    }
  }

  /// The readout's exposure (wired); false: none pending. Re-arms for the next one.
  bool next_exposure(Exposure& e) {
    const std::lock_guard<std::mutex> lock(pending_mutex);
    if (pending.empty()) {
      return false;
    }
    e = pending.front();
    pending.pop_front();
    if (!pending.empty()) {
      arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_TRIGGER_SOFTWARE, 1);
    }
    return true;
  }
};

namespace {

// The fake camera's GenICam with its trigger input named Line1 instead of Software (the same
// register value, which its thread takes as "triggered"): a controller then sets TriggerSource
// Line1 as on a camera wired to the trigger, and the input thread fires the trigger. Written to
// a temporary file for arv_gv_fake_camera_new_full, which reads it at once.
std::string wired_genicam_file(const std::string& serial) {
  ArvFakeCamera* probe = arv_fake_camera_new(serial.c_str());
  if (probe == nullptr) {
    throw std::runtime_error("the simulated GigE Vision camera '" + serial +
                             "': no fake camera (serial too long?)");
  }
  size_t size = 0;
  const char* xml = arv_fake_camera_get_genicam_xml(probe, &size);
  std::string text = xml != nullptr ? std::string(xml, size) : std::string();
  g_object_unref(probe);
  const std::size_t source = text.find("Name=\"TriggerSource\"");
  const std::string entry = "<EnumEntry Name=\"Software\"";
  const std::size_t at = source == std::string::npos ? source : text.find(entry, source);
  if (at == std::string::npos) {
    throw std::runtime_error(
        "the simulated GigE Vision camera: Aravis' fake camera has no TriggerSource entry "
        "'Software' to wire as Line1 (another Aravis version?)");
  }
  text.replace(at, entry.size(), "<EnumEntry Name=\"Line1\"");
  char path[] = "/tmp/linetrack-gige-XXXXXX.xml";
  const int fd = mkstemps(path, 4);
  if (fd < 0) {
    throw std::runtime_error(std::string("the simulated GigE Vision camera: temporary GenICam: ") +
                             std::strerror(errno));
  }
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ::close(fd);
  if (!ok) {
    ::unlink(path);
    throw std::runtime_error("the simulated GigE Vision camera: cannot write " + std::string(path));
  }
  return path;
}

// The fake camera's thread, once per triggered frame, right after the trigger reached it: the
// cell's image exposed now. It waits (at most one period) for the arm to move past the
// exposure; the noise is that of the tick whose slot the trigger came in.
void fill(ArvBuffer* buffer, void* data, guint32 /*exposure_us*/, guint32 /*gain*/,
          ArvPixelFormat format) {
  auto* impl = static_cast<GigeSimCamera::Impl*>(data);
  if (!impl->thread_set_up) {
    impl->thread_set_up = true;
    (void)pthread_setname_np(pthread_self(), "lt-simcam");
    impl->set_priority();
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
  // Software trigger: the camera exposes now, in the slot the trigger came in. Wired: the
  // exposure the input started at its edge (its tick is truth), read out now; the frame's stamp
  // is the exposure's, as a camera stamps its exposure start (CLOCK_REALTIME, like the fake
  // camera's own stamps).
  GigeSimCamera::Impl::Exposure e{now, impl->renderer.tick_at(now, impl->config.trigger_offset)};
  if (impl->pins && !impl->next_exposure(e)) {
    e.tick = -1;  // a trigger without an exposure (not from the line): a dark frame
  }
  if (impl->pins && e.tick >= 0) {
    timespec real{};
    clock_gettime(CLOCK_REALTIME, &real);
    const std::int64_t real_ns =
        static_cast<std::int64_t>(real.tv_sec) * 1'000'000'000 + real.tv_nsec;
    const std::int64_t real_minus_mono = real_ns - impl->clock.now().count();
    arv_buffer_set_timestamp(buffer, static_cast<guint64>(e.at.count() + real_minus_mono));
  }
  const std::chrono::nanoseconds exposure = e.at;
  const std::int64_t tick = e.tick;
  const bool whole = w == impl->renderer.width() && h == impl->renderer.height();
  // A camera always delivers an image: without the cell's (wrong ROI, or the exposure never
  // came) it is uniformly dark, and counted.
  if (whole && tick >= 0 &&
      impl->renderer.render(exposure, static_cast<std::uint64_t>(tick),
                            std::span<std::uint8_t>(p, size),
                            std::max(now, exposure) + impl->renderer.cell_period())) {
    write_frame_tag(std::span<std::uint8_t>(p, static_cast<std::size_t>(w)), tick);
    const std::int64_t delay =
        (exposure - impl->renderer.slot_trigger(tick, impl->config.trigger_offset)).count();
    impl->delay_sum_ns.fetch_add(delay, std::memory_order_relaxed);
    if (delay > impl->delay_max_ns.load(std::memory_order_relaxed)) {
      impl->delay_max_ns.store(delay, std::memory_order_relaxed);  // one writer: the camera thread
    }
    const std::int64_t readout = (now - exposure).count();
    impl->readout_sum_ns.fetch_add(readout, std::memory_order_relaxed);
    if (readout > impl->readout_max_ns.load(std::memory_order_relaxed)) {
      impl->readout_max_ns.store(readout, std::memory_order_relaxed);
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
  const bool wired = !config.gpio_sim_dir.empty();
  if (wired) {
    impl_->pins =
        std::make_unique<GpioSimPins>("simulated GigE Vision camera '" + config.serial + "'",
                                      config.gpio_sim_dir, config.trigger_line, config.strobe_line);
  }
  cell.enable_exposure_feed();
  if (wired) {
    const std::string genicam = wired_genicam_file(config.serial);
    impl_->gv = arv_gv_fake_camera_new_full(address(), config.serial.c_str(), genicam.c_str());
    ::unlink(genicam.c_str());
  } else {
    impl_->gv = arv_gv_fake_camera_new(address(), config.serial.c_str());
  }
  if (impl_->gv == nullptr || !arv_gv_fake_camera_is_running(impl_->gv)) {
    if (impl_->gv != nullptr) {
      g_object_unref(impl_->gv);
    }
    throw std::runtime_error("the simulated GigE Vision camera '" + config.serial +
                             "' did not start on " + address() + " (is loopback up?)");
  }
  ArvFakeCamera* fc = arv_gv_fake_camera_get_fake_camera(impl_->gv);
  impl_->fake = fc;
  if (wired) {
    size_t size = 0;
    const char* xml = arv_fake_camera_get_genicam_xml(fc, &size);
    if (xml == nullptr ||
        std::string_view(xml, size).find("<EnumEntry Name=\"Line1\"") == std::string_view::npos) {
      g_object_unref(impl_->gv);
      impl_->gv = nullptr;
      throw std::runtime_error("the simulated GigE Vision camera '" + config.serial +
                               "': its GenICam did not take the wired trigger input Line1");
    }
  }
  arv_fake_camera_set_fill_pattern(fc, fill, impl_.get());
  arv_fake_camera_set_trigger_frequency(fc, 2000.0);  // polls for a software trigger every 0.5 ms
  if (config.lost_ratio > 0.0) {
    g_object_set(impl_->gv, "gvsp-lost-ratio", config.lost_ratio, nullptr);
  }
  if (wired) {
    Impl* m = impl_.get();
    impl_->watcher = std::thread([m] { m->watch_loop(); });
  }
}

GigeSimCamera::~GigeSimCamera() {
  if (impl_ && impl_->watcher.joinable()) {
    impl_->stop = true;
    impl_->watcher.join();
  }
  if (impl_ && impl_->gv != nullptr) {
    g_object_unref(impl_->gv);  // joins the fake camera's thread
  }
}

GigeSimCameraStats GigeSimCamera::stats() const noexcept {
  GigeSimCameraStats s;
  s.frames = impl_->frames.load(std::memory_order_relaxed);
  s.blank = impl_->blank.load(std::memory_order_relaxed);
  s.triggers = impl_->triggers.load(std::memory_order_relaxed);
  s.strobes = impl_->strobes.load(std::memory_order_relaxed);
  s.missed = impl_->missed.load(std::memory_order_relaxed);
  if (s.frames > 0) {
    s.trigger_delay_mean = std::chrono::nanoseconds(
        impl_->delay_sum_ns.load(std::memory_order_relaxed) / static_cast<std::int64_t>(s.frames));
  }
  s.trigger_delay_max =
      std::chrono::nanoseconds(impl_->delay_max_ns.load(std::memory_order_relaxed));
  if (s.frames > 0) {
    s.readout_delay_mean =
        std::chrono::nanoseconds(impl_->readout_sum_ns.load(std::memory_order_relaxed) /
                                 static_cast<std::int64_t>(s.frames));
  }
  s.readout_delay_max =
      std::chrono::nanoseconds(impl_->readout_max_ns.load(std::memory_order_relaxed));
  return s;
}

}  // namespace linetrack::drivers::sim
