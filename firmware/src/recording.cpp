#include "linetrack/firmware/recording.hpp"

#include <pthread.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "linetrack/firmware/config_reader.hpp"
#include "recording_format.hpp"

#ifndef LINETRACK_VERSION
#define LINETRACK_VERSION "unknown"
#endif

namespace linetrack::firmware {

using drivers::mcap::CdrWriter;

const char* build_version() noexcept { return LINETRACK_VERSION; }

using detail::bytes_of;
using detail::encode_cycle;
using detail::kStreams;
using detail::put_joints;
using detail::put_vec;
using detail::read_text;

Recorder::Recorder(const RecordingOptions& options, const AppConfig& config)
    : options_(options),
      frame_bytes_(static_cast<std::size_t>(config.cycle.intrinsics.width_px) *
                   static_cast<std::size_t>(config.cycle.intrinsics.height_px)),
      ring_(std::make_unique<rt::SpscRing<RecordedCycle, 256>>()),
      frames_(16, frame_bytes_),
      image_(frame_bytes_) {
  channel_.assign(kStreams.size() + detail::kLiveStreams.size(), 0);
  sequence_.assign(channel_.size(), 0);
  if (!options_.file.empty()) {
    open_file(config);
  }
  thread_ = std::thread([this] {
    (void)pthread_setname_np(pthread_self(), "lt-rec");
    run();
  });
}

void Recorder::open_file(const AppConfig& config) {
  drivers::mcap::WriterOptions wo;
  wo.library = std::string("linetrack ") + build_version();
  writer_ = std::make_unique<drivers::mcap::Writer>(options_.file, wo);
  std::map<std::string, std::uint16_t> schema_ids;
  for (const detail::Stream& s : kStreams) {  // the live view's own streams are not recorded
    if (schema_ids.count(s.schema_name) == 0) {
      schema_ids[s.schema_name] = writer_->add_schema(
          s.schema_name, "ros2msg",
          std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(s.schema),
                                        std::strlen(s.schema)));
    }
    channel_[static_cast<std::size_t>(&s - kStreams.data())] =
        writer_->add_channel(s.topic, schema_ids[s.schema_name], "cdr");
  }
  drivers::mcap::Metadata m;
  m.name = "linetrack";
  m.metadata["format_version"] = kRecordingFormatVersion;
  m.metadata["build_version"] = build_version();
  m.metadata["overrides"] = nlohmann::json(options_.overrides).dump();
  m.metadata["frames"] = options_.full_frames ? "full" : "rows";
  m.metadata["config_file"] = options_.config_file;
  m.metadata["command"] = options_.command;
  writer_->write_metadata(m);
  drivers::mcap::Attachment a;
  a.name = "config.yaml";
  a.media_type = "application/yaml";
  a.data = bytes_of(read_text(options_.config_file));
  writer_->write_attachment(a);
  a.name = "feedforward.yaml";
  a.data = bytes_of(read_text(config.feedforward_file));
  writer_->write_attachment(a);
}

std::vector<LiveChannelSpec> live_channels() {
  std::vector<LiveChannelSpec> out;
  out.reserve(kStreams.size() + detail::kLiveStreams.size());
  for (const detail::Stream& s : kStreams) {
    out.push_back({s.topic, s.schema_name, s.schema});
  }
  for (const detail::Stream& s : detail::kLiveStreams) {
    out.push_back({s.topic, s.schema_name, s.schema});
  }
  return out;
}

Recorder::~Recorder() {
  try {
    finish();
  } catch (...) {  // NOLINT(bugprone-empty-catch): finish() reports; a destructor cannot
  }
}

std::span<std::uint8_t> Recorder::claim_frame_rt() noexcept {
  if (options_.wait_for_space) {
    while (frames_.size_approx() >= frames_.capacity() && !stop_.load()) {
      std::this_thread::yield();
    }
  }
  claimed_ = frames_.try_claim_rt();
  return claimed_ != nullptr ? claimed_->bytes : std::span<std::uint8_t>();
}

int Recorder::frame_view_stride_rt() noexcept {
  view_stride_ = options_.full_frames ? 1
                 : options_.live != nullptr && frames_to_live_image_ == 0
                     ? options_.live_image_scale
                     : 0;
  return view_stride_;
}

void Recorder::push_rt(RecordedCycle& c) noexcept {
  if (c.pixels && claimed_ != nullptr) {
    claimed_->header =
        FrameHeader{c.tick, c.io.frame.info.width, c.io.frame.info.height, view_stride_};
    frames_.publish_rt();
    claimed_ = nullptr;
    if (options_.live != nullptr && !options_.full_frames) {
      frames_to_live_image_ = view_stride_ > 0
                                  ? options_.live_image_every - 1
                                  : frames_to_live_image_ - (frames_to_live_image_ > 0);
    }
  }
  if (options_.wait_for_space) {
    while (ring_->size_approx() >= ring_->capacity() && !stop_.load()) {
      std::this_thread::yield();
    }
  }
  c.cycles_dropped_before = ring_->dropped();
  c.frames_dropped_before = frames_.dropped();
  (void)ring_->try_push_rt(c);
}

void Recorder::run() {
  RecordedCycle c;
  while (true) {
    const bool stopping = stop_.load();
    bool any = false;
    while (ring_->try_pop(c)) {
      any = true;
      if (error_.empty()) {
        try {
          write(c);
        } catch (const std::exception& e) {
          error_ = e.what();  // reported by finish(); the loop is never stopped by the recorder
        }
      }
      written_.fetch_add(1);
    }
    if (stopping && !any) {
      return;
    }
    if (!any) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
}

void Recorder::write_stats(std::int64_t tick, std::uint64_t cycles_dropped,
                           std::uint64_t frames_dropped) {
  stats_cycles_dropped_ = cycles_dropped;
  stats_frames_dropped_ = frames_dropped;
  CdrWriter w;
  w.put<std::int64_t>(tick).put<std::uint64_t>(stats_cycles_dropped_);
  w.put<std::uint64_t>(stats_frames_dropped_).put<std::uint64_t>(frames_missing_);
  emit(static_cast<std::size_t>(detail::StreamId::kStats),
       static_cast<std::uint64_t>(std::max<std::int64_t>(0, tick)), 0, w.bytes());
}

void Recorder::emit(std::size_t stream, std::uint64_t log_time, std::uint64_t publish_time,
                    std::span<const std::uint8_t> head, std::span<const std::uint8_t> tail) {
  if (writer_ && stream < kStreams.size()) {
    writer_->write_message(channel_[stream], sequence_[stream]++, log_time, publish_time, head,
                           tail);
  }
  if (options_.live != nullptr) {
    options_.live->publish(stream, log_time, head.data(), head.size(), tail.data(), tail.size());
  }
}

void Recorder::write(const RecordedCycle& c) {
  last_tick_ = c.tick;
  if (c.cycles_dropped_before != stats_cycles_dropped_ ||
      c.frames_dropped_before != stats_frames_dropped_) {
    // Before this cycle's messages: a reader knows the inputs are incomplete from here on,
    // even in a file cut off by a crash (the counts at the end would be lost with it).
    write_stats(c.tick, c.cycles_dropped_before, c.frames_dropped_before);
  }
  const auto t = static_cast<std::uint64_t>(std::max<std::int64_t>(0, c.out.stamp.count()));
  auto out = [&](detail::StreamId id, const CdrWriter& w) {
    emit(static_cast<std::size_t>(id), t, t, w.bytes());
  };
  for (std::size_t i = 0; i < c.events; ++i) {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::uint8_t>(static_cast<std::uint8_t>(c.event[i].kind));
    w.put<std::int64_t>(c.event[i].epoch_ns);
    put_vec(w, c.event[i].q);
    out(detail::StreamId::kEvents, w);
  }
  if (c.feedforward_changed) {
    const control::FeedforwardModel& m = c.feedforward;
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::uint64_t>(m.version);
    w.put<std::uint32_t>(static_cast<std::uint32_t>(m.future_taps));
    w.put<std::uint32_t>(static_cast<std::uint32_t>(m.past_taps));
    std::vector<double> weights;
    weights.reserve(control::kJoints * (m.future_taps + m.past_taps));
    for (std::size_t j = 0; j < control::kJoints; ++j) {
      weights.insert(weights.end(), m.future[j].begin(), m.future[j].begin() + m.future_taps);
      weights.insert(weights.end(), m.past[j].begin(), m.past[j].begin() + m.past_taps);
    }
    w.sequence<double>(weights);
    out(detail::StreamId::kFeedforward, w);
    CdrWriter wc;
    wc.put<std::int64_t>(c.tick).put<std::uint64_t>(m.version);
    wc.put<std::uint32_t>(static_cast<std::uint32_t>(m.cross_taps));
    wc.put<std::uint32_t>(static_cast<std::uint32_t>(m.past_taps));
    std::vector<double> cross;
    for (std::size_t j = 0; j < control::kJoints; ++j) {
      const std::vector<double> of = control::cross_weights(m, j);
      cross.insert(cross.end(), of.begin(), of.end());
    }
    wc.sequence<double>(cross);
    out(detail::StreamId::kFeedforwardCross, wc);
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::uint64_t>(c.params.version);
    w.put<double>(c.params.time_offset_s).put<double>(c.params.optical_axis_rotation_rad);
    w.put<double>(c.params.scale_error);
    out(detail::StreamId::kParams, w);
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).boolean(c.io.joints_read);
    w.put<std::uint8_t>(static_cast<std::uint8_t>(c.io.joints_status));
    w.put<std::int64_t>(c.io.joints.stamp.count());
    put_joints(w, c.io.joints.position);
    // The robot's own setpoint state: after skipped slots the cycle continues from it, so a
    // replay needs it to take the same decisions.
    w.boolean(c.io.joints.has_demand).boolean(c.io.joints.drives_moved_on);
    put_joints(w, c.io.joints.demand_position);
    put_joints(w, c.io.joints.demand_velocity);
    w.put<double>(c.io.joints.moved_periods);
    out(detail::StreamId::kJoints, w);
  }
  if (c.io.joints_read && c.io.joints.clock.device_time >= 0) {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::int64_t>(c.io.joints.clock.device_time);
    w.put<std::int64_t>(c.io.joints.clock.received.count());
    w.put<std::int64_t>(c.io.joints.stamp.count());
    w.put<double>(c.io.joints.clock.drift_ppm);
    out(detail::StreamId::kRobotClock, w);
  }
  bool pixels = false;
  bool pop_slot = false;
  std::span<const std::uint8_t> image;
  if (c.pixels) {
    const auto* slot = frames_.try_front();
    // A slot older than this cycle is the frame of a cycle the full cycle ring dropped: its
    // record never comes, so it is given back (else every later frame would wait behind it).
    while (slot != nullptr && slot->header.tick < c.tick) {
      frames_.pop();
      slot = frames_.try_front();
    }
    if (slot != nullptr && slot->header.tick == c.tick) {
      pixels = true;
      pop_slot = true;
      if (options_.live != nullptr && slot->header.view_stride > 0 &&
          (!options_.full_frames || live_frames_++ % options_.live_image_every == 0)) {
        publish_live_image(c, slot->header, slot->bytes.data());
      }
      const auto w = static_cast<std::size_t>(slot->header.width);
      const auto h = static_cast<std::size_t>(slot->header.height);
      if (options_.full_frames) {
        // Written from the slot where it is (one copy, into the chunk); given back after.
        image = std::span<const std::uint8_t>(slot->bytes).first(w * h);
        image_rows_ = static_cast<std::uint32_t>(h);
      } else {
        // The rows read, in call order, stacked: image row i is frame row rows[i] (a row
        // outside the frame stays zero). Nothing else: a zero-filled frame cost a replay most of
        // its time in decompressing and checking the zeros.
        image_rows_ = c.io.frame.rows_read;
        image_.assign(w * image_rows_, 0);
        for (std::size_t i = 0; i < c.io.frame.rows_read; ++i) {
          const int r = c.io.frame.rows[i];
          if (r >= 0 && static_cast<std::size_t>(r) < h) {
            std::memcpy(image_.data() + i * w, slot->bytes.data() + static_cast<std::size_t>(r) * w,
                        w);
          }
        }
        image = image_;
        frames_.pop();
        pop_slot = false;
      }
    }
  }
  if (c.io.frame.status == drivers::DriverStatus::kOk && !pixels) {
    ++frames_missing_;
  }
  {
    const drivers::FrameTake& f = c.io.frame;
    CdrWriter w;
    w.put<std::int64_t>(c.tick).boolean(c.io.frame_taken);
    w.put<std::uint8_t>(static_cast<std::uint8_t>(f.status)).put<std::uint64_t>(f.info.frame_id);
    w.put<std::int64_t>(f.info.trigger_stamp.count()).put<std::int32_t>(f.info.width);
    w.put<std::int32_t>(f.info.height);
    w.sequence<std::int16_t>(std::span<const std::int16_t>(f.rows.data(), f.rows_read));
    w.put<std::uint16_t>(f.rows_not_noted).boolean(pixels);
    out(detail::StreamId::kFrame, w);
  }
  if (c.io.frame.status == drivers::DriverStatus::kOk && c.io.frame.info.trigger_tick >= 0) {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::int64_t>(c.io.frame.info.trigger_tick);
    out(detail::StreamId::kPulse, w);
  }
  if (pixels) {
    const drivers::FrameInfo& info = c.io.frame.info;
    CdrWriter w;
    const std::int64_t ns = info.trigger_stamp.count();
    w.put<std::int32_t>(static_cast<std::int32_t>(ns / 1'000'000'000));
    w.put<std::uint32_t>(static_cast<std::uint32_t>(ns % 1'000'000'000));
    w.string("camera");
    w.put<std::uint32_t>(image_rows_);
    w.put<std::uint32_t>(static_cast<std::uint32_t>(info.width));
    w.string("mono8").put<std::uint8_t>(0).put<std::uint32_t>(
        static_cast<std::uint32_t>(info.width));
    w.put<std::uint32_t>(static_cast<std::uint32_t>(image.size()));  // sequence<uint8> length
    emit(static_cast<std::size_t>(detail::StreamId::kImage), t, t, w.bytes(), image);
    if (pop_slot) {
      frames_.pop();
    }
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).boolean(c.io.setpoint_sent);
    w.put<std::uint8_t>(static_cast<std::uint8_t>(c.io.setpoint_status));
    w.put<std::int64_t>(c.io.setpoint.stamp.count());
    put_joints(w, c.io.setpoint.position);
    out(detail::StreamId::kSetpoint, w);
  }
  {
    CdrWriter w;
    encode_cycle(w, c.out);
    out(detail::StreamId::kCycle, w);
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::int64_t>(c.compute_ns);
    out(detail::StreamId::kTiming, w);
  }
  if (options_.live != nullptr) {
    publish_live(c, t);
  }
}

void Recorder::set_estimates(adapt::AdaptationThread::Estimates* estimates) {
  const std::lock_guard<std::mutex> lock(estimates_mutex_);
  estimates_ = estimates;
}

void Recorder::publish_live(const RecordedCycle& c, std::uint64_t t) {
  const auto live = [&](detail::LiveStreamId id, const CdrWriter& w) {
    emit(kStreams.size() + static_cast<std::size_t>(id), t, t, w.bytes());
  };
  std::optional<adapt::EstimateReport> newest;
  {
    const std::lock_guard<std::mutex> lock(estimates_mutex_);
    if (estimates_ != nullptr) {
      newest = estimates_->read_rt();
    }
  }
  if (newest && newest->count != estimates_sent_) {
    const adapt::EstimateReport& e = *newest;
    estimates_sent_ = e.count;
    CdrWriter w;
    w.put<std::int64_t>(e.tick).put<std::uint64_t>(e.count);
    w.put<double>(e.rotation.rotation_rad).put<double>(e.rotation.se_rad);
    w.put<double>(e.rotation.time_offset_s).put<double>(e.rotation.se_time_offset_s);
    w.put<std::uint64_t>(e.rotation.equations).put<std::uint64_t>(e.rotation.rejected);
    w.boolean(e.rotation.accepted).put<std::uint64_t>(e.params.version);
    w.put<double>(e.params.time_offset_s).put<double>(e.params.optical_axis_rotation_rad);
    w.put<double>(e.params.scale_error);
    live(detail::LiveStreamId::kEstimate, w);
  }
  if (std::isfinite(c.truth_path_error_mm)) {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<double>(c.truth_path_error_mm).boolean(c.truth_evaluated);
    live(detail::LiveStreamId::kPathError, w);
  }
}

void Recorder::publish_live_image(const RecordedCycle& c, const FrameHeader& h,
                                  const std::uint8_t* pixels) {
  // Every k-th pixel of every k-th row (the rows the tap copied): a view, not a measurement.
  const int scale = options_.live_image_scale;
  constexpr int kMark = 8;  // px of red at each edge of a row read
  const int w = h.width / scale;
  const int rows = h.height / scale;
  live_image_.assign(static_cast<std::size_t>(w) * static_cast<std::size_t>(rows) * 3U, 0);
  for (int y = 0; y < rows; ++y) {
    const std::uint8_t* src =
        pixels + static_cast<std::size_t>(y) * static_cast<std::size_t>(scale) * h.width;
    std::uint8_t* dst = live_image_.data() + static_cast<std::size_t>(y) * w * 3U;
    for (std::size_t x = 0; x < static_cast<std::size_t>(w); ++x) {
      const std::uint8_t v = src[x * static_cast<std::size_t>(scale)];
      dst[3 * x] = v;
      dst[3 * x + 1] = v;
      dst[3 * x + 2] = v;
    }
  }
  for (std::size_t i = 0; i < c.io.frame.rows_read; ++i) {
    const int y = c.io.frame.rows[i] / scale;
    if (c.io.frame.rows[i] < 0 || y >= rows) {
      continue;
    }
    std::uint8_t* row = live_image_.data() + static_cast<std::size_t>(y) * w * 3U;
    for (int x = 0; x < std::min(kMark, w); ++x) {
      for (const int at : {x, w - 1 - x}) {
        const auto px = static_cast<std::size_t>(at) * 3U;
        row[px] = 255;
        row[px + 1] = 0;
        row[px + 2] = 0;
      }
    }
  }
  CdrWriter w8;
  const std::int64_t ns = c.io.frame.info.trigger_stamp.count();
  w8.put<std::int32_t>(static_cast<std::int32_t>(ns / 1'000'000'000));
  w8.put<std::uint32_t>(static_cast<std::uint32_t>(ns % 1'000'000'000));
  w8.string("camera");
  w8.put<std::uint32_t>(static_cast<std::uint32_t>(rows))
      .put<std::uint32_t>(static_cast<std::uint32_t>(w));
  w8.string("rgb8").put<std::uint8_t>(0).put<std::uint32_t>(static_cast<std::uint32_t>(w * 3));
  w8.put<std::uint32_t>(static_cast<std::uint32_t>(live_image_.size()));
  const auto t = static_cast<std::uint64_t>(std::max<std::int64_t>(0, c.out.stamp.count()));
  emit(kStreams.size() + static_cast<std::size_t>(detail::LiveStreamId::kImage), t, t, w8.bytes(),
       live_image_);
}

void Recorder::finish() {
  if (finished_) {
    return;
  }
  finished_ = true;
  stop_.store(true);
  if (thread_.joinable()) {
    thread_.join();
  }
  if (error_.empty()) {
    write_stats(last_tick_, ring_->dropped(), frames_.dropped());
    if (writer_) {
      writer_->close();
    }
  }
  if (!error_.empty()) {
    throw std::runtime_error((options_.file.empty() ? std::string("live view") : options_.file) +
                             ": recording failed: " + error_);
  }
}

}  // namespace linetrack::firmware
