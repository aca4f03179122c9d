#include "linetrack/firmware/recording.hpp"

#include <pthread.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cstring>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <sstream>

#include "linetrack/drivers/mcap/cdr.hpp"
#include "linetrack/firmware/config_reader.hpp"

#ifndef LINETRACK_VERSION
#define LINETRACK_VERSION "unknown"
#endif

namespace linetrack::firmware {

using drivers::mcap::CdrReader;
using drivers::mcap::CdrWriter;
using drivers::mcap::FormatError;

const char* build_version() noexcept { return LINETRACK_VERSION; }

namespace {

constexpr const char* kImageSchema =
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

struct Stream {
  const char* topic;
  const char* schema_name;
  const char* schema;
};

// One channel per stream; the schema texts are the exact field order of the encoders below.
constexpr std::array<Stream, 9> kStreams = {{
    {"/robot/joints", "linetrack_msgs/msg/JointSample",
     "int64 tick\nbool read\nuint8 status\nint64 stamp_ns\nfloat64[6] position\n"
     "bool has_demand\nbool drives_moved_on\nfloat64[6] demand_position\n"
     "float64[6] demand_velocity\nfloat64 moved_periods\n"},
    {"/camera/frame", "linetrack_msgs/msg/FrameTake",
     "int64 tick\nbool taken\nuint8 status\nuint64 frame_id\nint64 trigger_stamp_ns\n"
     "int32 width\nint32 height\nint16[] rows_read\nuint16 rows_not_noted\nbool pixels\n"},
    {"/camera/image", "sensor_msgs/msg/Image", kImageSchema},
    {"/loop/params", "linetrack_msgs/msg/CalibrationParams",
     "int64 tick\nuint64 version\nfloat64 time_offset_s\nfloat64 optical_axis_rotation_rad\n"
     "float64 scale_error\n"},
    {"/loop/events", "linetrack_msgs/msg/LoopEvent",
     "int64 tick\nuint8 kind  # 0 start, 1 hold, 2 robot held, 3 track\nint64 epoch_ns\n"
     "float64[6] q\n"},
    {"/robot/setpoint", "linetrack_msgs/msg/JointSetpoint",
     "int64 tick\nbool sent\nuint8 status\nint64 stamp_ns\nfloat64[6] position\n"},
    {"/loop/cycle", "linetrack_msgs/msg/CycleRecord",
     "int64 tick\nint64 stamp_ns\nuint8 robot_status\nfloat64[6] q_measured\n"
     "float64[6] q_desired\nfloat64[6] q_command\nuint8 motion\nuint32 run_id\nbool frame\n"
     "uint64 frame_id\nint64 frame_step\nint64 trigger_stamp_ns\nfloat64[] xi\nfloat64[] eta\n"
     "bool[] valid\nuint32 rows_ok\nuint32 rows_failed\nuint32[] row_status\n"
     "float64 measured_pixel_error_px\nbool limit_position\nbool limit_velocity\n"
     "bool limit_acceleration\nbool limit_non_finite\nbool ik_failed\nuint64 params_version\n"},
    {"/loop/timing", "linetrack_msgs/msg/CycleTiming", "int64 tick\nint64 compute_ns\n"},
    {"/recorder/stats", "linetrack_msgs/msg/RecorderStats",
     "int64 tick\nuint64 cycles_dropped\nuint64 frames_dropped\nuint64 frames_missing\n"},
}};

std::string read_text(const std::string& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    throw std::runtime_error(file + ": cannot read");
  }
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::vector<std::uint8_t> bytes_of(const std::string& s) { return {s.begin(), s.end()}; }

template <class V>
void put_joints(CdrWriter& w, const V& q) {
  for (std::size_t j = 0; j < 6; ++j) {
    w.put<double>(q[j]);
  }
}

void put_vec(CdrWriter& w, const control::JointVector& q) {
  for (Eigen::Index j = 0; j < 6; ++j) {
    w.put<double>(q[j]);
  }
}

control::JointVector get_vec(CdrReader& r) {
  control::JointVector q;
  for (Eigen::Index j = 0; j < 6; ++j) {
    q[j] = r.get<double>();
  }
  return q;
}

drivers::DriverStatus status_of(CdrReader& r) {
  const auto s = r.get<std::uint8_t>();
  if (s > static_cast<std::uint8_t>(drivers::DriverStatus::kFault)) {
    r.fail("driver status " + std::to_string(s) + " unknown");
  }
  return static_cast<drivers::DriverStatus>(s);
}

void encode_cycle(CdrWriter& w, const rt::CycleRecord& c) {
  w.put<std::int64_t>(c.tick).put<std::int64_t>(c.stamp.count());
  w.put<std::uint8_t>(static_cast<std::uint8_t>(c.robot_status));
  put_vec(w, c.q_measured);
  put_vec(w, c.q_desired);
  put_vec(w, c.q_command);
  w.put<std::uint8_t>(static_cast<std::uint8_t>(c.motion)).put<std::uint32_t>(c.run_id);
  w.boolean(c.frame).put<std::uint64_t>(c.frame_id).put<std::int64_t>(c.frame_step);
  w.put<std::int64_t>(c.trigger_stamp.count());
  const std::size_t n = std::min(c.rows.count, c.rows.xi.size());
  w.sequence<double>(std::span<const double>(c.rows.xi.data(), n));
  w.sequence<double>(std::span<const double>(c.rows.eta.data(), n));
  w.put<std::uint32_t>(static_cast<std::uint32_t>(n));
  for (std::size_t i = 0; i < n; ++i) {
    w.boolean(c.rows.valid[i]);
  }
  w.put<std::uint32_t>(static_cast<std::uint32_t>(c.rows_ok));
  w.put<std::uint32_t>(static_cast<std::uint32_t>(c.rows_failed));
  w.sequence<std::uint32_t>(std::span<const std::uint32_t>(c.row_status));
  w.put<double>(c.measured_pixel_error_px);
  w.boolean(c.limits.position).boolean(c.limits.velocity).boolean(c.limits.acceleration);
  w.boolean(c.limits.non_finite).boolean(c.ik_failed).put<std::uint64_t>(c.params_version);
}

rt::CycleRecord decode_cycle(CdrReader& r) {
  rt::CycleRecord c;
  c.tick = r.get<std::int64_t>();
  c.stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
  c.robot_status = status_of(r);
  c.q_measured = get_vec(r);
  c.q_desired = get_vec(r);
  c.q_command = get_vec(r);
  const auto motion = r.get<std::uint8_t>();
  if (motion > static_cast<std::uint8_t>(rt::Motion::kTestMotion)) {
    r.fail("motion " + std::to_string(motion) + " unknown");
  }
  c.motion = static_cast<rt::Motion>(motion);
  c.run_id = r.get<std::uint32_t>();
  c.frame = r.boolean();
  c.frame_id = r.get<std::uint64_t>();
  c.frame_step = r.get<std::int64_t>();
  c.trigger_stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
  const auto xi = r.sequence<double>(c.rows.xi.size());
  const auto eta = r.sequence<double>(c.rows.eta.size());
  const auto valid = r.get<std::uint32_t>();
  if (xi.size() != eta.size() || valid != xi.size()) {
    r.fail("xi, eta and valid differ in length");
  }
  c.rows.count = xi.size();
  for (std::size_t i = 0; i < xi.size(); ++i) {
    c.rows.xi[i] = xi[i];
    c.rows.eta[i] = eta[i];
    c.rows.valid[i] = r.boolean();
  }
  c.rows_ok = r.get<std::uint32_t>();
  c.rows_failed = r.get<std::uint32_t>();
  const auto status = r.sequence<std::uint32_t>(c.row_status.size());
  if (status.size() != c.row_status.size()) {
    r.fail("row_status has " + std::to_string(status.size()) + " entries, expected " +
           std::to_string(c.row_status.size()));
  }
  std::copy(status.begin(), status.end(), c.row_status.begin());
  c.measured_pixel_error_px = r.get<double>();
  c.limits.position = r.boolean();
  c.limits.velocity = r.boolean();
  c.limits.acceleration = r.boolean();
  c.limits.non_finite = r.boolean();
  c.ik_failed = r.boolean();
  c.params_version = r.get<std::uint64_t>();
  return c;
}

}  // namespace

Recorder::Recorder(const RecordingOptions& options, const AppConfig& config)
    : options_(options),
      frame_bytes_(static_cast<std::size_t>(config.cycle.intrinsics.width_px) *
                   static_cast<std::size_t>(config.cycle.intrinsics.height_px)),
      ring_(std::make_unique<rt::SpscRing<RecordedCycle, 256>>()),
      frames_(16, frame_bytes_),
      image_(frame_bytes_) {
  drivers::mcap::WriterOptions wo;
  wo.library = std::string("linetrack ") + build_version();
  writer_ = std::make_unique<drivers::mcap::Writer>(options_.file, wo);
  std::map<std::string, std::uint16_t> schema_ids;
  for (const Stream& s : kStreams) {
    if (schema_ids.count(s.schema_name) == 0) {
      schema_ids[s.schema_name] = writer_->add_schema(
          s.schema_name, "ros2msg",
          std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(s.schema),
                                        std::strlen(s.schema)));
    }
    channel_[s.topic] = writer_->add_channel(s.topic, schema_ids[s.schema_name], "cdr");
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
  thread_ = std::thread([this] {
    (void)pthread_setname_np(pthread_self(), "lt-rec");
    run();
  });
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

void Recorder::push_rt(const RecordedCycle& c) noexcept {
  if (c.pixels && claimed_ != nullptr) {
    claimed_->header = FrameHeader{c.tick, c.io.frame.info.width, c.io.frame.info.height};
    frames_.publish_rt();
    claimed_ = nullptr;
  }
  if (options_.wait_for_space) {
    while (ring_->size_approx() >= ring_->capacity() && !stop_.load()) {
      std::this_thread::yield();
    }
  }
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
    if (error_.empty() &&
        (ring_->dropped() != stats_cycles_dropped_ || frames_.dropped() != stats_frames_dropped_)) {
      try {
        write_stats(last_tick_);
      } catch (const std::exception& e) {
        error_ = e.what();
      }
    }
    if (stopping && !any) {
      return;
    }
    if (!any) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
}

void Recorder::write_stats(std::int64_t tick) {
  stats_cycles_dropped_ = ring_->dropped();
  stats_frames_dropped_ = frames_.dropped();
  CdrWriter w;
  w.put<std::int64_t>(tick).put<std::uint64_t>(stats_cycles_dropped_);
  w.put<std::uint64_t>(stats_frames_dropped_).put<std::uint64_t>(frames_missing_);
  const std::string topic = "/recorder/stats";
  writer_->write_message(channel_[topic], sequence_[topic]++,
                         static_cast<std::uint64_t>(std::max<std::int64_t>(0, tick)), 0, w.bytes());
}

void Recorder::write(const RecordedCycle& c) {
  last_tick_ = c.tick;
  const auto t = static_cast<std::uint64_t>(std::max<std::int64_t>(0, c.out.stamp.count()));
  auto emit = [&](const char* topic, const CdrWriter& w) {
    writer_->write_message(channel_[topic], sequence_[topic]++, t, t, w.bytes());
  };
  for (std::size_t i = 0; i < c.events; ++i) {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::uint8_t>(static_cast<std::uint8_t>(c.event[i].kind));
    w.put<std::int64_t>(c.event[i].epoch_ns);
    put_vec(w, c.event[i].q);
    emit("/loop/events", w);
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::uint64_t>(c.params.version);
    w.put<double>(c.params.time_offset_s).put<double>(c.params.optical_axis_rotation_rad);
    w.put<double>(c.params.scale_error);
    emit("/loop/params", w);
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
    emit("/robot/joints", w);
  }
  bool pixels = false;
  if (c.pixels) {
    const auto* slot = frames_.try_front();
    if (slot != nullptr && slot->header.tick == c.tick) {
      pixels = true;
      const auto w = static_cast<std::size_t>(slot->header.width);
      const auto h = static_cast<std::size_t>(slot->header.height);
      image_.assign(w * h, 0);
      if (options_.full_frames) {
        std::memcpy(image_.data(), slot->bytes.data(), w * h);
      } else {
        for (std::size_t i = 0; i < c.io.frame.rows_read; ++i) {
          const int r = c.io.frame.rows[i];
          if (r >= 0 && static_cast<std::size_t>(r) < h) {
            std::memcpy(image_.data() + static_cast<std::size_t>(r) * w,
                        slot->bytes.data() + static_cast<std::size_t>(r) * w, w);
          }
        }
      }
      frames_.pop();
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
    emit("/camera/frame", w);
  }
  if (pixels) {
    const drivers::FrameInfo& info = c.io.frame.info;
    CdrWriter w;
    const std::int64_t ns = info.trigger_stamp.count();
    w.put<std::int32_t>(static_cast<std::int32_t>(ns / 1'000'000'000));
    w.put<std::uint32_t>(static_cast<std::uint32_t>(ns % 1'000'000'000));
    w.string("camera");
    w.put<std::uint32_t>(static_cast<std::uint32_t>(info.height));
    w.put<std::uint32_t>(static_cast<std::uint32_t>(info.width));
    w.string("mono8").put<std::uint8_t>(0).put<std::uint32_t>(
        static_cast<std::uint32_t>(info.width));
    w.sequence<std::uint8_t>(std::span<const std::uint8_t>(image_));
    emit("/camera/image", w);
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).boolean(c.io.setpoint_sent);
    w.put<std::uint8_t>(static_cast<std::uint8_t>(c.io.setpoint_status));
    w.put<std::int64_t>(c.io.setpoint.stamp.count());
    put_joints(w, c.io.setpoint.position);
    emit("/robot/setpoint", w);
  }
  {
    CdrWriter w;
    encode_cycle(w, c.out);
    emit("/loop/cycle", w);
  }
  {
    CdrWriter w;
    w.put<std::int64_t>(c.tick).put<std::int64_t>(c.compute_ns);
    emit("/loop/timing", w);
  }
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
    write_stats(last_tick_);
    writer_->close();
  }
  if (!error_.empty()) {
    throw std::runtime_error(options_.file + ": recording failed: " + error_);
  }
}

Recording load_recording(const std::string& file) {
  drivers::mcap::Reader reader(file);
  return load_recording(reader, file);
}

Recording load_recording(drivers::mcap::Reader& reader, const std::string& file) {
  Recording rec;
  rec.file = file;
  auto cycle_at = [&](std::int64_t tick) -> Recording::Cycle& {
    if (rec.cycles.empty() || rec.cycles.back().rec.tick != tick) {
      rec.cycles.emplace_back();
      rec.cycles.back().rec.tick = tick;
    }
    return rec.cycles.back();
  };
  auto on_message = [&](const drivers::mcap::MessageView& m) {
    // The reader delivers no message whose channel it has not seen.
    const std::string& t = reader.channels().at(m.channel_id).topic;
    const std::string what = file + ": message " + std::to_string(m.sequence) + " on " + t +
                             " (chunk at offset " + std::to_string(m.chunk_offset) + ")";
    CdrReader r(m.data, what);
    if (t == "/robot/joints") {
      Recording::Cycle& c = cycle_at(r.get<std::int64_t>());
      c.rec.io.joints_read = r.boolean();
      c.rec.io.joints_status = status_of(r);
      c.rec.io.joints.stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
      r.array(c.rec.io.joints.position);
      c.rec.io.joints.has_demand = r.boolean();
      c.rec.io.joints.drives_moved_on = r.boolean();
      r.array(c.rec.io.joints.demand_position);
      r.array(c.rec.io.joints.demand_velocity);
      c.rec.io.joints.moved_periods = r.get<double>();
    } else if (t == "/camera/frame") {
      Recording::Cycle& c = cycle_at(r.get<std::int64_t>());
      drivers::FrameTake& f = c.rec.io.frame;
      c.rec.io.frame_taken = r.boolean();
      f.status = status_of(r);
      f.info.frame_id = r.get<std::uint64_t>();
      f.info.trigger_stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
      f.info.width = r.get<std::int32_t>();
      f.info.height = r.get<std::int32_t>();
      if (f.info.width < 0 || f.info.height < 0 || f.info.width > 16384 || f.info.height > 16384) {
        r.fail("implausible frame size");
      }
      const auto rows = r.sequence<std::int16_t>(drivers::kMaxRowsRead);
      f.rows_read = static_cast<std::uint16_t>(rows.size());
      std::copy(rows.begin(), rows.end(), f.rows.begin());
      f.rows_not_noted = r.get<std::uint16_t>();
      c.rec.pixels = r.boolean();
    } else if (t == "/camera/image") {
      (void)r.get<std::int32_t>();
      (void)r.get<std::uint32_t>();
      (void)r.string();
      const auto h = r.get<std::uint32_t>();
      const auto w = r.get<std::uint32_t>();
      if (r.string() != "mono8") {
        r.fail("only mono8 images are replayed");
      }
      (void)r.get<std::uint8_t>();
      (void)r.get<std::uint32_t>();
      const auto data = r.byte_sequence();
      if (data.size() != static_cast<std::size_t>(w) * h) {
        r.fail("image data is not height x width bytes");
      }
      if (rec.cycles.empty()) {
        r.fail("image before its frame");
      }
      Recording::Cycle& c = rec.cycles.back();
      if (static_cast<std::uint32_t>(c.rec.io.frame.info.width) != w ||
          static_cast<std::uint32_t>(c.rec.io.frame.info.height) != h) {
        r.fail("image size differs from its frame");
      }
      c.pixels.assign(data.begin(), data.end());
    } else if (t == "/loop/params") {
      Recording::Cycle& c = cycle_at(r.get<std::int64_t>());
      c.rec.params.version = r.get<std::uint64_t>();
      c.rec.params.time_offset_s = r.get<double>();
      c.rec.params.optical_axis_rotation_rad = r.get<double>();
      c.rec.params.scale_error = r.get<double>();
    } else if (t == "/loop/events") {
      Recording::Cycle& c = cycle_at(r.get<std::int64_t>());
      if (c.rec.events >= kMaxEventsPerCycle) {
        r.fail("more than " + std::to_string(kMaxEventsPerCycle) + " events in one cycle");
      }
      LoopEvent& e = c.rec.event[c.rec.events++];
      const auto kind = r.get<std::uint8_t>();
      if (kind > static_cast<std::uint8_t>(LoopEventKind::kTrack)) {
        r.fail("event kind " + std::to_string(kind) + " unknown");
      }
      e.kind = static_cast<LoopEventKind>(kind);
      e.epoch_ns = r.get<std::int64_t>();
      e.q = get_vec(r);
    } else if (t == "/robot/setpoint") {
      Recording::Cycle& c = cycle_at(r.get<std::int64_t>());
      c.rec.io.setpoint_sent = r.boolean();
      c.rec.io.setpoint_status = status_of(r);
      c.rec.io.setpoint.stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
      r.array(c.rec.io.setpoint.position);
    } else if (t == "/loop/cycle") {
      rt::CycleRecord out = decode_cycle(r);
      Recording::Cycle& c = cycle_at(out.tick);
      c.rec.out = out;
      c.have_out = true;
    } else if (t == "/loop/timing") {
      Recording::Cycle& c = cycle_at(r.get<std::int64_t>());
      c.rec.compute_ns = r.get<std::int64_t>();
    } else if (t == "/recorder/stats") {
      (void)r.get<std::int64_t>();
      rec.cycles_dropped = r.get<std::uint64_t>();
      rec.frames_dropped = r.get<std::uint64_t>();
      (void)r.get<std::uint64_t>();
    } else {
      throw FormatError(what + ": unknown channel", m.chunk_offset);
    }
  };
  (void)reader.read(on_message);
  // A recording cut off (and recovered by record-fix) may end inside a cycle: that cycle's
  // outputs never made it, so it is not replayed.
  if (!rec.cycles.empty() && !rec.cycles.back().have_out) {
    rec.cycles.pop_back();
    rec.incomplete_tail = true;
  }
  // Schemas must be the ones this build writes: anything else is another format.
  for (const Stream& s : kStreams) {
    bool found = false;
    for (const auto& [id, ch] : reader.channels()) {
      if (ch.topic != s.topic) {
        continue;
      }
      found = true;
      const auto sit = reader.schemas().find(ch.schema_id);
      const std::string text = sit == reader.schemas().end()
                                   ? std::string()
                                   : std::string(sit->second.data.begin(), sit->second.data.end());
      if (sit == reader.schemas().end() || sit->second.name != s.schema_name ||
          sit->second.encoding != "ros2msg" || text != s.schema || ch.message_encoding != "cdr") {
        throw FormatError(file + ": channel " + ch.topic + " has an unknown schema (" +
                              (sit == reader.schemas().end() ? "none" : sit->second.name) +
                              "): not a recording of this format",
                          0);
      }
    }
    if (!found) {
      throw FormatError(file + ": channel " + std::string(s.topic) + " missing", 0);
    }
  }
  for (const auto& entry : reader.channels()) {
    const std::string& name = entry.second.topic;
    if (std::none_of(kStreams.begin(), kStreams.end(),
                     [&](const Stream& s) { return name == s.topic; })) {
      throw FormatError(file + ": unexpected channel " + name, 0);
    }
  }
  const drivers::mcap::Metadata* meta = nullptr;
  for (const auto& m : reader.metadata()) {
    if (m.name == "linetrack") {
      meta = &m;
    }
  }
  if (meta == nullptr) {
    throw FormatError(file + ": no 'linetrack' metadata record: not a linetrack recording", 0);
  }
  auto key = [&](const char* k) {
    const auto it = meta->metadata.find(k);
    if (it == meta->metadata.end()) {
      throw FormatError(file + ": metadata 'linetrack' lacks key '" + std::string(k) + "'", 0);
    }
    return it->second;
  };
  rec.format_version = key("format_version");
  if (rec.format_version != kRecordingFormatVersion) {
    throw ConfigError(file + ": recording format version " + rec.format_version +
                      ", this build reads version " + kRecordingFormatVersion +
                      " (recorded by linetrack " + key("build_version") + ")");
  }
  rec.build_version = key("build_version");
  rec.full_frames = key("frames") == "full";
  try {
    rec.overrides = nlohmann::json::parse(key("overrides")).get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    throw FormatError(file + ": metadata 'linetrack' key 'overrides': " + e.what(), 0);
  }
  for (const auto& a : reader.attachments()) {
    if (a.name == "config.yaml") {
      rec.config_yaml.assign(a.data.begin(), a.data.end());
    } else if (a.name == "feedforward.yaml") {
      rec.feedforward_yaml.assign(a.data.begin(), a.data.end());
    }
  }
  if (rec.config_yaml.empty() || rec.feedforward_yaml.empty()) {
    throw FormatError(file + ": attachment config.yaml or feedforward.yaml missing", 0);
  }
  return rec;
}

drivers::mcap::ReadReport fix_recording(const std::string& in, const std::string& out) {
  drivers::mcap::Reader reader(in);
  std::vector<std::pair<std::vector<std::uint8_t>, drivers::mcap::MessageView>> messages;
  drivers::mcap::ReadReport report = reader.read(
      [&](const drivers::mcap::MessageView& m) {
        messages.emplace_back(std::vector<std::uint8_t>(m.data.begin(), m.data.end()), m);
      },
      drivers::mcap::ReadMode::kRecover);
  drivers::mcap::WriterOptions wo;
  wo.library = reader.library();
  wo.profile = reader.profile();
  drivers::mcap::Writer w(out, wo);
  std::map<std::uint16_t, std::uint16_t> schema_id;
  for (const auto& [id, s] : reader.schemas()) {
    schema_id[id] = w.add_schema(s.name, s.encoding, s.data);
  }
  std::map<std::uint16_t, std::uint16_t> channel_id;
  for (const auto& [id, c] : reader.channels()) {
    channel_id[id] = w.add_channel(c.topic, c.schema_id == 0 ? 0 : schema_id.at(c.schema_id),
                                   c.message_encoding, c.metadata);
  }
  for (const auto& m : reader.metadata()) {
    w.write_metadata(m);
  }
  for (const auto& a : reader.attachments()) {
    w.write_attachment(a);
  }
  for (const auto& [data, m] : messages) {
    w.write_message(channel_id.at(m.channel_id), m.sequence, m.log_time, m.publish_time, data);
  }
  w.close();
  return report;
}

}  // namespace linetrack::firmware
