#include "linetrack/drivers/camera/aravis_camera.hpp"

#include <arv.h>
#include <dirent.h>
#include <pthread.h>
#include <sched.h>
#include <time.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <thread>
#include <vector>

#include "gige_open.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/rt/spsc_ring.hpp"
#include "linetrack/rt/triple_buffer.hpp"

namespace linetrack::drivers {
namespace {

std::chrono::nanoseconds now_of(clockid_t id) noexcept {
  timespec t{};
  clock_gettime(id, &t);
  return std::chrono::seconds(t.tv_sec) + std::chrono::nanoseconds(t.tv_nsec);
}

/// Throws CameraError naming the camera and @p what if @p error is set.
void check(GError* error, const std::string& camera, const std::string& what) {
  if (error != nullptr) {
    const std::string msg = error->message != nullptr ? error->message : "unknown error";
    g_error_free(error);
    throw CameraError("camera '" + camera + "': " + what + ": " + msg);
  }
}

/// Thread ids of this process whose name (comm) is @p name.
std::vector<pid_t> threads_named(const std::string& name) {
  std::vector<pid_t> out;
  DIR* dir = opendir("/proc/self/task");
  if (dir == nullptr) {
    return out;
  }
  while (const dirent* e = readdir(dir)) {
    if (e->d_name[0] == '.') {
      continue;
    }
    std::ifstream comm(std::string("/proc/self/task/") + e->d_name + "/comm");
    std::string n;
    if (std::getline(comm, n) && n == name) {
      out.push_back(static_cast<pid_t>(std::stoi(e->d_name)));
    }
  }
  closedir(dir);
  return out;
}

/// Aravis' GigE Vision stream thread receives every packet of a frame: at SCHED_OTHER a loaded
/// host delays it by many milliseconds and frames arrive late in bursts. Found by its name among
/// the threads that were not there before the stream was made, renamed for `top -H`.
void set_up_stream_thread(const std::vector<pid_t>& before, int priority) {
  for (const pid_t tid : threads_named("arv_gv_stream")) {
    if (std::find(before.begin(), before.end(), tid) != before.end()) {
      continue;
    }
    std::ofstream(std::string("/proc/self/task/") + std::to_string(tid) + "/comm") << "lt-gvstream";
    if (priority > 0) {
      sched_param sp{};
      sp.sched_priority = priority;
      (void)sched_setscheduler(tid, SCHED_FIFO, &sp);  // best effort, like the other threads
    }
  }
}

struct Frame {
  std::vector<std::uint8_t> pixels;
  FrameInfo info;
};

struct TriggerRecord {
  std::int64_t tick = 0;
  std::int64_t stamp_ns = 0;
  std::uint64_t seq = 0;  // software triggers fired before this one
};

}  // namespace

struct AravisCamera::Impl {
  AravisCameraConfig config;
  ArvCamera* camera = nullptr;
  ArvStream* stream = nullptr;
  bool software = false;
  std::size_t payload = 0;
  rt::TripleBuffer<Frame> frames;
  rt::SpscRing<TriggerRecord, 64> triggers;
  std::atomic<bool> stop{true};
  std::thread acquisition;
  std::thread trigger_thread;
  std::chrono::nanoseconds period{std::chrono::milliseconds(20)};
  // Acquisition thread's state.
  bool have_id = false;
  std::uint64_t last_id = 0;
  // The last kHistory software triggers by sequence number (acquisition thread's).
  static constexpr std::size_t kHistory = 64;
  std::array<TriggerRecord, kHistory> history{};
  bool have_trigger = false;
  std::uint64_t newest_seq = 0;
  bool synced = false;         // frame ids are tied to trigger sequence numbers
  std::uint64_t last_seq = 0;  // the trigger of the frame with last_id
  std::int64_t min_offset = std::numeric_limits<std::int64_t>::max();
  std::int64_t max_offset = std::numeric_limits<std::int64_t>::min();
  bool have_ref = false;  // free clock: ref_x holds the smallest stamp - trigger of a used tie
  std::int64_t ref_x = 0;
  std::int64_t max_stamp_error_seen = 0;
  static constexpr std::uint64_t kNoSeq = ~std::uint64_t{0};
  static constexpr std::chrono::nanoseconds kClockTolerance{2000};
  // Counters (written by the acquisition thread, read anywhere).
  std::atomic<std::uint64_t> n_frames{0}, n_incomplete{0}, n_timeouts{0}, n_dropped{0},
      n_repeated{0}, n_overwritten{0}, n_late{0}, n_trigger_records_lost{0}, n_triggers{0},
      n_resyncs{0}, n_triggers_skipped{0}, n_stamp_rejected{0};
  std::atomic<std::int64_t> offset{0}, spread{0}, max_stamp_error_ns{0}, sum_stamp_error_ns{0};

  void trigger_loop(std::chrono::nanoseconds epoch) {
    (void)pthread_setname_np(pthread_self(), "lt-trigger");
    if (config.trigger_priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.trigger_priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort: skips tell
    }
    std::uint64_t seq = 0;
    for (std::int64_t k = 0; !stop.load(std::memory_order_relaxed); ++k) {
      const std::chrono::nanoseconds planned = epoch + k * period + config.trigger_offset;
      sleep_until_monotonic(planned);
      if (stop.load(std::memory_order_relaxed)) {
        break;
      }
      // Recorded before the command: the frame it causes may be popped before the command
      // returns. A failed command gives no frame (a timeout or an id gap counts it).
      std::chrono::nanoseconds t = now_of(CLOCK_MONOTONIC);
      // Stamped at least twice the clock tolerance after the slot's instant: a frame exposed
      // before it (a late frame of the previous trigger) then never fits this trigger's
      // window while lying in the previous slot.
      while (t < planned + 2 * kClockTolerance) {
        t = now_of(CLOCK_MONOTONIC);
      }
      if (t - planned > period / 2) {
        ++n_triggers_skipped;  // its frame would belong to the next step: leave the slot out
        k = std::max(k, (t - epoch - config.trigger_offset) / period);
        continue;
      }
      if (!triggers.try_push_rt(TriggerRecord{k, t.count(), seq++})) {
        ++n_trigger_records_lost;
      }
      GError* error = nullptr;
      arv_camera_software_trigger(camera, &error);
      ++n_triggers;
      if (error != nullptr) {
        g_error_free(error);
      }
      const std::int64_t next = (now_of(CLOCK_MONOTONIC) - epoch) / period + 1;
      k = std::max(k, next - 1);
    }
  }

  void acquisition_loop() {
    (void)pthread_setname_np(pthread_self(), "lt-cam");
    if (config.stream_priority > 0) {
      sched_param sp{};
      sp.sched_priority = config.stream_priority;
      (void)pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);  // best effort
    }
    const auto timeout_us = static_cast<guint64>(config.frame_timeout.count() / 1000);
    while (!stop.load(std::memory_order_relaxed)) {
      ArvBuffer* b = arv_stream_timeout_pop_buffer(stream, timeout_us);
      if (b == nullptr) {
        continue;  // nothing in the time: with a trigger running, the missing ids tell
      }
      handle(b);
      arv_stream_push_buffer(stream, b);
    }
  }

  /// Free device clock: the trigger a frame belongs to. Each software trigger yields one frame
  /// and block ids count up by one per frame, so once one frame is tied to its trigger (the
  /// newest fired before its leader arrived) the next ones follow by id. A tie the arrival
  /// contradicts (the trigger fired after the leader came, or more than a period before it: a
  /// trigger without a frame) is redone by arrival and counted. The leader's arrival, not the
  /// frame's completion, is what counts: a complete frame held back behind a damaged one still
  /// belongs to its own trigger.
  /// @p proven: the tie follows by id from one the arrival confirmed. A tie made by arrival
  /// alone is not: a late leader makes the newest trigger before it the wrong one.
  bool match_trigger(std::uint64_t seq, bool by_id, std::chrono::nanoseconds host,
                     TriggerRecord& out, bool& proven) noexcept {
    proven = false;
    if (by_id) {
      const TriggerRecord& h = history[seq % kHistory];
      if (h.seq == seq && h.stamp_ns <= host.count() &&
          host.count() - h.stamp_ns < period.count()) {
        out = h;
        proven = true;
        return true;
      }
    }
    ++n_resyncs;
    if (!have_trigger) {
      return false;
    }
    for (std::uint64_t i = 0; i < kHistory && i <= newest_seq; ++i) {
      const TriggerRecord& h = history[(newest_seq - i) % kHistory];
      if (h.seq == newest_seq - i && h.stamp_ns <= host.count()) {
        out = h;
        return true;
      }
    }
    return false;
  }

  /// Host device clock: the one trigger at most max_stamp_error before the exposure the camera
  /// stamped (@p expected: its stamp on CLOCK_MONOTONIC minus the stamp delay). None, or more
  /// than one (cannot happen: triggers are half a period apart, the window a quarter period
  /// wide): false.
  bool trigger_at(std::chrono::nanoseconds expected, TriggerRecord& out,
                  std::int64_t& error_ns) const noexcept {
    int found = 0;
    for (const TriggerRecord& h : history) {
      if (h.seq == kNoSeq) {
        continue;
      }
      // One-sided: a camera exposes after its trigger reached it; kClockTolerance covers the
      // stamp's resolution (1 us for Aravis' fake camera) and the clock mapping.
      const std::int64_t e = expected.count() - h.stamp_ns;
      if (e >= -kClockTolerance.count() && e <= config.max_stamp_error.count()) {
        out = h;
        error_ns = e;
        ++found;
      }
    }
    return found == 1;
  }

  /// Free device clock: the tie by id checked by the camera's stamp. @p x is the stamp (mapped
  /// by the least transfer delay) minus the trigger: constant for right ties up to the jitter of
  /// the trigger's way, a period off for a tie one trigger off. Relative to the smallest x of
  /// the ties used so far.
  bool stamp_consistent(std::int64_t x, std::int64_t& error_ns) noexcept {
    if (!have_ref) {
      ref_x = x;
      have_ref = true;
    }
    error_ns = x - ref_x;
    if (std::abs(error_ns) > config.max_stamp_error.count()) {
      if (std::abs(error_ns) > period.count() / 2) {
        synced = false;  // the id chain is off by a trigger: tie again by arrival
      }
      return false;
    }
    ref_x = std::min(ref_x, x);
    return true;
  }

  void handle(ArvBuffer* b) {
    TriggerRecord t;
    while (triggers.try_pop(t)) {
      history[t.seq % kHistory] = t;
      newest_seq = t.seq;
      have_trigger = true;
    }
    const ArvBufferStatus status = arv_buffer_get_status(b);
    // GigE Vision block ids are 16 bit and skip 0 when they wrap.
    const std::uint64_t id = arv_buffer_get_frame_id(b);
    if (id == 0) {
      // No leader packet arrived: the frame has no id (0 is never used). Only its status counts.
      if (status == ARV_BUFFER_STATUS_TIMEOUT) {
        ++n_timeouts;
      } else {
        ++n_incomplete;
      }
      return;
    }
    std::uint64_t step = 0;
    if (have_id) {
      // Steps forward on the cycle 1..65535 (0 is skipped).
      step = id >= last_id ? id - last_id : (0xFFFF - last_id) + id;
      if (step == 0) {
        ++n_repeated;  // the same frame again: never handed on twice
        return;
      }
      if (step > 0x7FFF) {
        ++n_repeated;  // an older frame delivered late (reordered): not newer, never handed on
        return;
      }
      n_dropped += step - 1;
    }
    const bool by_id = have_id && synced;
    const std::uint64_t seq = last_seq + step;
    have_id = true;
    last_id = id;
    last_seq = seq;
    if (status == ARV_BUFFER_STATUS_TIMEOUT) {
      ++n_timeouts;
      return;
    }
    if (status != ARV_BUFFER_STATUS_SUCCESS) {
      ++n_incomplete;
      return;
    }
    size_t size = 0;
    const auto* data = static_cast<const std::uint8_t*>(arv_buffer_get_data(b, &size));
    const int w = arv_buffer_get_image_width(b);
    const int h = arv_buffer_get_image_height(b);
    if (data == nullptr || w != config.width || h != config.height ||
        size < static_cast<std::size_t>(w) * static_cast<std::size_t>(h) ||
        arv_buffer_get_image_pixel_format(b) != ARV_PIXEL_FORMAT_MONO_8) {
      ++n_incomplete;
      return;
    }
    // The realtime - monotonic offset now, read between two monotonic readings.
    const std::chrono::nanoseconds mono_before = now_of(CLOCK_MONOTONIC);
    const std::chrono::nanoseconds real_now = now_of(CLOCK_REALTIME);
    const std::chrono::nanoseconds mono_now = now_of(CLOCK_MONOTONIC);
    const std::chrono::nanoseconds real_minus_mono =
        real_now - (mono_before + (mono_now - mono_before) / 2);
    // Host arrival: CLOCK_REALTIME of the leader packet, mapped (no stamp: now).
    const auto host_real = static_cast<std::int64_t>(arv_buffer_get_system_timestamp(b));
    const std::chrono::nanoseconds host =
        host_real <= 0 ? mono_now
                       : std::min(mono_now, std::chrono::nanoseconds(host_real) - real_minus_mono);
    const auto device = arv_buffer_get_timestamp(b);
    const std::int64_t off = host.count() - static_cast<std::int64_t>(device);
    min_offset = std::min(min_offset, off);
    max_offset = std::max(max_offset, off);
    spread.store(max_offset - min_offset, std::memory_order_relaxed);
    std::chrono::nanoseconds device_mono{0};
    if (config.clock == DeviceClock::kHost) {
      device_mono = std::chrono::nanoseconds(static_cast<std::int64_t>(device)) - real_minus_mono;
      offset.store(-real_minus_mono.count(), std::memory_order_relaxed);
    } else {
      device_mono = std::chrono::nanoseconds(static_cast<std::int64_t>(device) + min_offset);
      offset.store(min_offset, std::memory_order_relaxed);
    }
    TriggerRecord trigger;
    std::int64_t stamp_error = 0;
    if (software) {
      if (config.clock == DeviceClock::kHost) {
        if (!trigger_at(device_mono - config.stamp_delay, trigger, stamp_error)) {
          ++n_stamp_rejected;  // delayed on its way to the camera, or its trigger not kept
          return;
        }
      } else {
        bool proven = false;
        if (match_trigger(seq, by_id, host, trigger, proven)) {
          last_seq = trigger.seq;
          synced = true;
        }
        if (!proven) {
          // Tied by arrival only (the first frame, or after a contradiction): not handed on;
          // the next frame's tie by id checks this one.
          return;
        }
        const std::int64_t x = (device_mono - config.stamp_delay).count() - trigger.stamp_ns;
        if (!stamp_consistent(x, stamp_error)) {
          ++n_stamp_rejected;
          return;
        }
      }
    }
    Frame& f = frames.back();
    std::copy_n(data, f.pixels.size(), f.pixels.begin());
    f.info.frame_id = id;
    f.info.width = w;
    f.info.height = h;
    f.info.device_stamp = device;
    f.info.host_stamp = host;
    f.info.device_mono = device_mono;
    f.info.trigger_stamp = software ? std::chrono::nanoseconds(trigger.stamp_ns) : device_mono;
    max_stamp_error_seen = std::max(max_stamp_error_seen, std::abs(stamp_error));
    max_stamp_error_ns.store(max_stamp_error_seen, std::memory_order_relaxed);
    sum_stamp_error_ns.fetch_add(std::abs(stamp_error), std::memory_order_relaxed);
    // Complete more than a period after its trigger: the loop takes it two or more steps late.
    if (mono_now - f.info.trigger_stamp > period) {
      ++n_late;
    }
    ++n_frames;
    if (frames.publish()) {
      ++n_overwritten;
    }
  }
};

AravisCamera::AravisCamera(const AravisCameraConfig& config) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.config = config;
  const std::string& name = config.device;
  GError* error = nullptr;
  m.camera = gige::open_camera(config);
  try {
    arv_camera_set_pixel_format(m.camera, ARV_PIXEL_FORMAT_MONO_8, &error);
    check(error, name, "pixel format Mono8");
    arv_camera_set_region(m.camera, config.offset_x, config.offset_y, config.width, config.height,
                          &error);
    check(error, name,
          "region " + std::to_string(config.width) + "x" + std::to_string(config.height));
    gint x = 0;
    gint y = 0;
    gint w = 0;
    gint h = 0;
    arv_camera_get_region(m.camera, &x, &y, &w, &h, &error);
    check(error, name, "region");
    if (w != config.width || h != config.height || x != config.offset_x || y != config.offset_y) {
      throw CameraError("camera '" + name + "': region " + std::to_string(config.width) + "x" +
                        std::to_string(config.height) + "+" + std::to_string(config.offset_x) +
                        "+" + std::to_string(config.offset_y) + " not accepted (got " +
                        std::to_string(w) + "x" + std::to_string(h) + "+" + std::to_string(x) +
                        "+" + std::to_string(y) + ")");
    }
    arv_camera_set_exposure_time(m.camera, config.exposure_s * 1e6, &error);
    check(error, name, "exposure time");
    if (config.gain >= 0.0) {
      arv_camera_set_gain(m.camera, config.gain, &error);
      check(error, name, "gain");
    }
    if (config.trigger == "Off") {
      arv_camera_clear_triggers(m.camera, &error);
    } else {
      arv_camera_set_trigger(m.camera, config.trigger.c_str(), &error);
      m.software = config.trigger == "Software";
    }
    check(error, name, "trigger '" + config.trigger + "'");
    if (arv_camera_is_gv_device(m.camera)) {
      if (config.packet_size > 0) {
        arv_camera_gv_set_packet_size(m.camera, config.packet_size, &error);
      } else {
        (void)arv_camera_gv_auto_packet_size(m.camera, &error);
      }
      check(error, name, "packet size");
    }
    m.payload = arv_camera_get_payload(m.camera, &error);
    check(error, name, "payload");
    const std::vector<pid_t> before = threads_named("arv_gv_stream");
    m.stream = arv_camera_create_stream(m.camera, nullptr, nullptr, &error);
    check(error, name, "stream");
    set_up_stream_thread(before, config.stream_priority);
    if (ARV_IS_GV_STREAM(m.stream)) {
      g_object_set(m.stream, "packet-resend",
                   config.packet_resend ? ARV_GV_STREAM_PACKET_RESEND_ALWAYS
                                        : ARV_GV_STREAM_PACKET_RESEND_NEVER,
                   nullptr);
      const auto set_us = [&](const char* property, std::chrono::nanoseconds value) {
        if (value.count() <= 0) {
          return;
        }
        if (g_object_class_find_property(G_OBJECT_GET_CLASS(m.stream), property) == nullptr) {
          throw CameraError("camera '" + name + "': this Aravis has no stream property '" +
                            property + "'");
        }
        g_object_set(m.stream, property,
                     static_cast<guint>(std::max<std::int64_t>(1, value.count() / 1000)), nullptr);
      };
      set_us("frame-retention", config.frame_retention);
      set_us("packet-timeout", config.packet_timeout);
    }
    for (std::size_t i = 0; i < std::max<std::size_t>(config.buffers, 2); ++i) {
      arv_stream_push_buffer(m.stream, arv_buffer_new_allocate(m.payload));
    }
    for (Frame& f : m.frames.slots()) {
      f.pixels.assign(
          static_cast<std::size_t>(config.width) * static_cast<std::size_t>(config.height), 0);
    }
  } catch (...) {
    if (m.stream != nullptr) {
      g_object_unref(m.stream);
    }
    g_object_unref(m.camera);
    throw;
  }
}

AravisCamera::~AravisCamera() {
  stop();
  g_object_unref(impl_->stream);
  g_object_unref(impl_->camera);
}

void AravisCamera::start(std::chrono::nanoseconds epoch, std::chrono::nanoseconds period) {
  stop();
  Impl& m = *impl_;
  m.period = period;
  m.stop = false;
  // A new run: ids, trigger matching and the clock mapping start over (no thread runs here;
  // a camera may restart its block ids).
  m.have_id = false;
  m.have_trigger = false;
  m.synced = false;
  m.last_seq = 0;
  m.have_ref = false;
  m.max_stamp_error_seen = 0;
  m.max_stamp_error_ns = 0;
  m.sum_stamp_error_ns = 0;
  for (TriggerRecord& r : m.history) {
    r.seq = Impl::kNoSeq;
  }
  TriggerRecord t;
  while (m.triggers.try_pop(t)) {
  }
  m.min_offset = std::numeric_limits<std::int64_t>::max();
  m.max_offset = std::numeric_limits<std::int64_t>::min();
  GError* error = nullptr;
  arv_camera_start_acquisition(m.camera, &error);
  check(error, m.config.device, "start acquisition");
  m.acquisition = std::thread([&m] { m.acquisition_loop(); });
  if (m.software) {
    m.trigger_thread = std::thread([&m, epoch] { m.trigger_loop(epoch); });
  }
}

void AravisCamera::stop() {
  Impl& m = *impl_;
  if (m.stop.exchange(true)) {
    return;
  }
  if (m.trigger_thread.joinable()) {
    m.trigger_thread.join();
  }
  if (m.acquisition.joinable()) {
    m.acquisition.join();
  }
  GError* error = nullptr;
  arv_camera_stop_acquisition(m.camera, &error);
  if (error != nullptr) {
    g_error_free(error);  // stopping a camera that went away: nothing left to do
  }
}

DriverStatus AravisCamera::try_take_frame_rt(FrameInfo& info) noexcept {
  if (!impl_->frames.try_take_rt()) {
    return DriverStatus::kNoData;
  }
  info = impl_->frames.front().info;
  return DriverStatus::kOk;
}

std::span<const std::uint8_t> AravisCamera::row_rt(int row) noexcept {
  const Frame& f = impl_->frames.front();
  if (row < 0 || row >= f.info.height || f.info.width <= 0) {
    return {};
  }
  const auto w = static_cast<std::size_t>(f.info.width);
  return {f.pixels.data() + static_cast<std::size_t>(row) * w, w};
}

CameraStats AravisCamera::stats() const noexcept {
  const Impl& m = *impl_;
  CameraStats s;
  s.frames = m.n_frames.load(std::memory_order_relaxed);
  s.incomplete = m.n_incomplete.load(std::memory_order_relaxed);
  s.timeouts = m.n_timeouts.load(std::memory_order_relaxed);
  s.dropped = m.n_dropped.load(std::memory_order_relaxed);
  s.repeated = m.n_repeated.load(std::memory_order_relaxed);
  s.overwritten = m.n_overwritten.load(std::memory_order_relaxed);
  s.late = m.n_late.load(std::memory_order_relaxed);
  s.trigger_records_lost = m.n_trigger_records_lost.load(std::memory_order_relaxed);
  s.triggers = m.n_triggers.load(std::memory_order_relaxed);
  s.trigger_resyncs = m.n_resyncs.load(std::memory_order_relaxed);
  s.triggers_skipped = m.n_triggers_skipped.load(std::memory_order_relaxed);
  s.stamp_rejected = m.n_stamp_rejected.load(std::memory_order_relaxed);
  s.max_stamp_error_ns = m.max_stamp_error_ns.load(std::memory_order_relaxed);
  s.sum_stamp_error_ns = m.sum_stamp_error_ns.load(std::memory_order_relaxed);
  if (m.stream != nullptr && ARV_IS_GV_STREAM(m.stream)) {
    guint64 resent = 0;
    guint64 missing = 0;
    arv_gv_stream_get_statistics(ARV_GV_STREAM(m.stream), &resent, &missing);
    s.resent_packets = resent;
    s.missing_packets = missing;
  }
  return s;
}

std::int64_t AravisCamera::device_offset_ns() const noexcept {
  return impl_->offset.load(std::memory_order_relaxed);
}

std::int64_t AravisCamera::device_offset_spread_ns() const noexcept {
  return impl_->spread.load(std::memory_order_relaxed);
}

}  // namespace linetrack::drivers
