#include "linetrack/firmware/recording_reader.hpp"

#include <algorithm>
#include <cstring>
#include <map>
#include <nlohmann/json.hpp>

#include "linetrack/firmware/config_reader.hpp"
#include "recording_format.hpp"

namespace linetrack::firmware {

using detail::CdrReader;
using detail::kStreams;
using detail::StreamId;
using drivers::mcap::FormatError;
using drivers::mcap::MessageView;

/// What a message is, for an error message built only when one is thrown.
struct RecordingReader::Context {
  const RecordingReader* self;
  const MessageView* m;
  static std::string describe(const void* p) {
    const auto* c = static_cast<const Context*>(p);
    const auto& channels = c->self->reader_.channels();
    const auto it = channels.find(c->m->channel_id);
    return c->self->info_.file + ": message " + std::to_string(c->m->sequence) + " on " +
           (it == channels.end() ? std::string("?") : it->second.topic) + " (chunk at offset " +
           std::to_string(c->m->chunk_offset) + ")";
  }
};

RecordingReader::RecordingReader(const std::string& file)
    : owned_(std::make_unique<drivers::mcap::Reader>(file)), reader_(*owned_) {
  info_.file = file;
  read_info();
}

RecordingReader::RecordingReader(drivers::mcap::Reader& reader, std::string file)
    : reader_(reader) {
  info_.file = std::move(file);
  read_info();
}

RecordingReader::~RecordingReader() = default;

void RecordingReader::read_info() {
  const std::string& file = info_.file;
  have_held_ = reader_.next(held_);
  const drivers::mcap::Metadata* meta = nullptr;
  for (const auto& m : reader_.metadata()) {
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
  info_.format_version = key("format_version");
  // Versions 2 and 3 are version 4 without the streams it brought (/robot/clock in 3,
  // /camera/pulse in 4): read too. Checked before the channels, so a file of another version
  // says so rather than naming a channel it does not know.
  const int version = info_.format_version == "2"   ? 2
                      : info_.format_version == "3" ? 3
                      : info_.format_version == "4" ? 4
                      : info_.format_version == "5" ? 5
                      : info_.format_version == "6" ? 6
                      : info_.format_version == kRecordingFormatVersion
                          ? std::stoi(kRecordingFormatVersion)
                          : 0;
  if (version == 0) {
    throw ConfigError(file + ": recording format version " + info_.format_version +
                      ", this build reads versions 2 to " + kRecordingFormatVersion +
                      " (recorded by linetrack " + key("build_version") + ")");
  }
  // Every channel declared so far must be one of this format's, with this build's schema; all
  // of them are declared before the first message.
  for (const auto& entry : reader_.channels()) {
    (void)stream_of(entry.first);
  }
  for (const detail::Stream& s : kStreams) {
    if (s.since_version > version) {
      continue;
    }
    const bool found = std::any_of(reader_.channels().begin(), reader_.channels().end(),
                                   [&](const auto& e) { return e.second.topic == s.topic; });
    if (!found) {
      throw FormatError(file + ": channel " + std::string(s.topic) + " missing", 0);
    }
  }
  info_.build_version = key("build_version");
  info_.full_frames = key("frames") == "full";
  try {
    info_.overrides = nlohmann::json::parse(key("overrides")).get<std::vector<std::string>>();
  } catch (const nlohmann::json::exception& e) {
    throw FormatError(file + ": metadata 'linetrack' key 'overrides': " + e.what(), 0);
  }
  for (const auto& a : reader_.attachments()) {
    if (a.name == "config.yaml") {
      info_.config_yaml.assign(a.data.begin(), a.data.end());
    } else if (a.name == "feedforward.yaml") {
      info_.feedforward_yaml.assign(a.data.begin(), a.data.end());
    }
  }
  if (info_.config_yaml.empty() || info_.feedforward_yaml.empty()) {
    throw FormatError(file + ": attachment config.yaml or feedforward.yaml missing", 0);
  }
}

// The stream of @p channel, checked the first time it is seen: a topic of this format with
// this build's schema, else the file is another format.
int RecordingReader::stream_of(std::uint16_t channel) {
  if (channel < stream_of_channel_.size() && stream_of_channel_[channel] >= 0) {
    return stream_of_channel_[channel];
  }
  const std::string& file = info_.file;
  // The reader delivers no message whose channel it has not seen.
  const drivers::mcap::Channel& ch = reader_.channels().at(channel);
  const auto s = std::find_if(kStreams.begin(), kStreams.end(),
                              [&](const detail::Stream& st) { return ch.topic == st.topic; });
  if (s == kStreams.end()) {
    throw FormatError(file + ": unexpected channel " + ch.topic, 0);
  }
  const auto sit = reader_.schemas().find(ch.schema_id);
  const std::string text = sit == reader_.schemas().end()
                               ? std::string()
                               : std::string(sit->second.data.begin(), sit->second.data.end());
  if (sit == reader_.schemas().end() || sit->second.name != s->schema_name ||
      sit->second.encoding != "ros2msg" || text != s->schema || ch.message_encoding != "cdr") {
    throw FormatError(file + ": channel " + ch.topic + " has an unknown schema (" +
                          (sit == reader_.schemas().end() ? "none" : sit->second.name) +
                          "): not a recording of this format",
                      0);
  }
  if (stream_of_channel_.size() <= channel) {
    stream_of_channel_.resize(static_cast<std::size_t>(channel) + 1, -1);
  }
  stream_of_channel_[channel] = static_cast<std::int8_t>(s - kStreams.begin());
  return stream_of_channel_[channel];
}

void RecordingReader::start_cycle(std::int64_t tick) {
  cur_.rec = RecordedCycle{};
  cur_.rec.tick = tick;
  cur_.have_out = false;
  cur_.image = false;  // the pixels buffer is kept for reuse (no allocation per cycle)
  // The recorder writes its counts before the first cycle after a drop.
  cur_.cycles_dropped_before = cycles_dropped_;
  cur_.frames_dropped_before = frames_dropped_;
  have_cur_ = true;
}

bool RecordingReader::next(ReadCycle& c) {
  while (true) {
    MessageView m;
    if (have_held_) {
      m = held_;
      have_held_ = false;
    } else if (!reader_.next(m)) {
      for (const auto& entry : reader_.channels()) {  // channels declared after the last message
        (void)stream_of(entry.first);
      }
      if (have_cur_) {
        have_cur_ = false;
        if (cur_.have_out) {
          std::swap(c, cur_);
          return true;
        }
        incomplete_tail_ = true;  // cut off inside its cycle: its outputs never made it
      }
      return false;
    }
    const int stream = stream_of(m.channel_id);
    const auto id = static_cast<StreamId>(stream);
    if (id != StreamId::kImage && id != StreamId::kStats) {
      // Every per-cycle message starts with its tick (CDR: after the 4-byte header).
      std::int64_t tick = 0;
      if (m.data.size() >= 12) {
        std::memcpy(&tick, m.data.data() + 4, sizeof tick);
        if (have_cur_ && tick != cur_.rec.tick) {
          held_ = m;  // the first message of the next cycle: its view stays valid until then
          have_held_ = true;
          have_cur_ = false;
          std::swap(c, cur_);
          return true;
        }
      }
      if (!have_cur_) {
        start_cycle(tick);
      }
    }
    decode(stream, m);
  }
}

void RecordingReader::decode(int stream, const MessageView& m) {
  const Context ctx{this, &m};
  CdrReader r(m.data, &Context::describe, &ctx);
  ReadCycle& c = cur_;
  switch (static_cast<StreamId>(stream)) {
    case StreamId::kJoints: {
      (void)r.get<std::int64_t>();
      c.rec.io.joints_read = r.boolean();
      c.rec.io.joints_status = detail::status_of(r);
      c.rec.io.joints.stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
      r.array(c.rec.io.joints.position);
      c.rec.io.joints.has_demand = r.boolean();
      c.rec.io.joints.drives_moved_on = r.boolean();
      r.array(c.rec.io.joints.demand_position);
      r.array(c.rec.io.joints.demand_velocity);
      c.rec.io.joints.moved_periods = r.get<double>();
      break;
    }
    case StreamId::kFrame: {
      (void)r.get<std::int64_t>();
      drivers::FrameTake& f = c.rec.io.frame;
      c.rec.io.frame_taken = r.boolean();
      f.status = detail::status_of(r);
      f.info.frame_id = r.get<std::uint64_t>();
      f.info.trigger_stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
      f.info.width = r.get<std::int32_t>();
      f.info.height = r.get<std::int32_t>();
      if (f.info.width < 0 || f.info.height < 0 || f.info.width > 16384 || f.info.height > 16384) {
        r.fail("implausible frame size");
      }
      f.rows_read = static_cast<std::uint16_t>(
          r.sequence_into<std::int16_t>(std::span<std::int16_t>(f.rows.data(), f.rows.size())));
      f.rows_not_noted = r.get<std::uint16_t>();
      c.rec.pixels = r.boolean();
      break;
    }
    case StreamId::kImage: {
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
      if (!have_cur_) {
        r.fail("image before its frame");
      }
      const drivers::FrameTake& f = c.rec.io.frame;
      const bool full = info_.full_frames;
      if (static_cast<std::uint32_t>(f.info.width) != w ||
          (full ? static_cast<std::uint32_t>(f.info.height) != h : f.rows_read != h)) {
        r.fail(full ? "image size differs from its frame"
                    : "image is not the frame's width x the rows it read");
      }
      c.image = true;
      if (full) {
        c.pixels.assign(data.begin(), data.end());
        c.pixel_rows.clear();
        break;
      }
      // Rows mode: image row i is frame row rows[i]. Put back where the frame had them; a
      // reused buffer of the same size has the rows of its last cycle zeroed.
      const std::size_t frame_bytes =
          static_cast<std::size_t>(w) * static_cast<std::size_t>(f.info.height);
      if (c.pixels.size() != frame_bytes) {
        c.pixels.assign(frame_bytes, 0);
      } else {
        for (const std::int16_t row : c.pixel_rows) {
          std::memset(c.pixels.data() + static_cast<std::size_t>(row) * w, 0, w);
        }
      }
      c.pixel_rows.clear();
      for (std::size_t i = 0; i < f.rows_read; ++i) {
        const int row = f.rows[i];
        if (row >= 0 && row < f.info.height) {
          std::memcpy(c.pixels.data() + static_cast<std::size_t>(row) * w, data.data() + i * w, w);
          c.pixel_rows.push_back(static_cast<std::int16_t>(row));
        }
      }
      break;
    }
    case StreamId::kParams: {
      (void)r.get<std::int64_t>();
      c.rec.params.version = r.get<std::uint64_t>();
      c.rec.params.time_offset_s = r.get<double>();
      c.rec.params.optical_axis_rotation_rad = r.get<double>();
      c.rec.params.scale_error = r.get<double>();
      break;
    }
    case StreamId::kEvents: {
      (void)r.get<std::int64_t>();
      if (c.rec.events >= kMaxEventsPerCycle) {
        r.fail("more than " + std::to_string(kMaxEventsPerCycle) + " events in one cycle");
      }
      LoopEvent& e = c.rec.event[c.rec.events++];
      const auto kind = r.get<std::uint8_t>();
      if (kind > static_cast<std::uint8_t>(LoopEventKind::kRobotSilent)) {
        r.fail("event kind " + std::to_string(kind) + " unknown");
      }
      e.kind = static_cast<LoopEventKind>(kind);
      e.epoch_ns = r.get<std::int64_t>();
      e.q = detail::get_vec(r);
      break;
    }
    case StreamId::kSetpoint: {
      (void)r.get<std::int64_t>();
      c.rec.io.setpoint_sent = r.boolean();
      c.rec.io.setpoint_status = detail::status_of(r);
      c.rec.io.setpoint.stamp = std::chrono::nanoseconds(r.get<std::int64_t>());
      r.array(c.rec.io.setpoint.position);
      break;
    }
    case StreamId::kCycle: {
      c.rec.out = detail::decode_cycle(r);
      c.have_out = true;
      break;
    }
    case StreamId::kTiming: {
      (void)r.get<std::int64_t>();
      c.rec.compute_ns = r.get<std::int64_t>();
      break;
    }
    case StreamId::kStats: {
      (void)r.get<std::int64_t>();
      cycles_dropped_ = r.get<std::uint64_t>();
      frames_dropped_ = r.get<std::uint64_t>();
      (void)r.get<std::uint64_t>();
      break;
    }
    case StreamId::kRobotClock: {
      (void)r.get<std::int64_t>();
      drivers::DeviceClockSample& k = c.rec.io.joints.clock;
      k.device_time = r.get<std::int64_t>();
      k.received = std::chrono::nanoseconds(r.get<std::int64_t>());
      (void)r.get<std::int64_t>();  // the stamp: /robot/joints has it
      k.drift_ppm = r.get<double>();
      break;
    }
    case StreamId::kPulse: {
      (void)r.get<std::int64_t>();
      c.rec.io.frame.info.trigger_tick = r.get<std::int64_t>();
      break;
    }
    case StreamId::kFeedforward: {
      (void)r.get<std::int64_t>();
      control::FeedforwardModel& model = c.rec.feedforward;
      model = control::FeedforwardModel{};  // weights and version; replay checks the taps
      model.version = r.get<std::uint64_t>();
      const auto future = r.get<std::uint32_t>();
      const auto past = r.get<std::uint32_t>();
      if (future > control::kMaxFutureTaps || past > control::kMaxPastTaps) {
        r.fail("more taps than this build's model holds");
      }
      model.future_taps = future;
      model.past_taps = past;
      const std::vector<double> w = r.sequence<double>(control::kJoints * (future + past));
      if (w.size() != control::kJoints * (future + past)) {
        r.fail("weights are not 6 x (future_taps + past_taps)");
      }
      std::size_t i = 0;
      for (std::size_t j = 0; j < control::kJoints; ++j) {
        for (std::size_t k = 0; k < future; ++k) {
          model.future[j][k] = w[i++];
        }
        for (std::size_t k = 0; k < past; ++k) {
          model.past[j][k] = w[i++];
        }
      }
      c.rec.feedforward_changed = true;
      break;
    }
    case StreamId::kFeedforwardCross: {
      (void)r.get<std::int64_t>();
      control::FeedforwardModel& model = c.rec.feedforward;
      if (!c.rec.feedforward_changed || r.get<std::uint64_t>() != model.version) {
        r.fail("cross weights without the /loop/feedforward message of their version");
      }
      const auto cross = r.get<std::uint32_t>();
      const auto past = r.get<std::uint32_t>();
      if (cross > control::kMaxCrossTaps || cross > model.future_taps || past != model.past_taps) {
        r.fail(
            "cross taps beyond this build's model or the model's future taps, or other past taps");
      }
      model.cross_taps = cross;
      const std::size_t per = cross > 0 ? cross + past : 0;
      const std::vector<double> w =
          r.sequence<double>(control::kJoints * (control::kJoints - 1) * per);
      if (w.size() != control::kJoints * (control::kJoints - 1) * per) {
        r.fail("cross weights are not 6 x 5 x (cross_taps + past_taps)");
      }
      const std::size_t of_joint = (control::kJoints - 1) * per;
      for (std::size_t j = 0; j < control::kJoints; ++j) {
        control::set_cross_weights(model, j,
                                   std::span<const double>(w).subspan(j * of_joint, of_joint));
      }
      break;
    }
  }
}

Recording load_recording(const std::string& file) {
  drivers::mcap::Reader reader(file);
  return load_recording(reader, file);
}

Recording load_recording(drivers::mcap::Reader& reader, const std::string& file) {
  RecordingReader in(reader, file);
  Recording rec;
  static_cast<RecordingInfo&>(rec) = in.info();
  ReadCycle c;
  while (in.next(c)) {
    rec.cycles.push_back(std::move(c));
    c = ReadCycle{};
  }
  rec.cycles_dropped = in.cycles_dropped();
  rec.frames_dropped = in.frames_dropped();
  rec.incomplete_tail = in.incomplete_tail();
  return rec;
}

drivers::mcap::ReadReport fix_recording(const std::string& in, const std::string& out) {
  drivers::mcap::Reader reader(in);
  drivers::mcap::MessageView m;
  bool more = false;
  std::string problem;
  auto pull = [&] {
    try {
      more = reader.next(m);
    } catch (const FormatError& e) {
      more = false;
      problem = e.what();
    }
  };
  pull();  // the header and everything up to the first message
  drivers::mcap::WriterOptions wo;
  wo.library = reader.library();
  wo.profile = reader.profile();
  drivers::mcap::Writer w(out, wo);
  // Schemas, channels, metadata and attachments go out in the order they were read, each
  // before the first message after it.
  std::map<std::uint16_t, std::uint16_t> schema_id;
  std::map<std::uint16_t, std::uint16_t> channel_id;
  std::size_t metadata_done = 0;
  std::size_t attachments_done = 0;
  auto sync = [&] {
    for (const auto& [id, s] : reader.schemas()) {
      if (schema_id.count(id) == 0) {
        schema_id[id] = w.add_schema(s.name, s.encoding, s.data);
      }
    }
    for (const auto& [id, c] : reader.channels()) {
      if (channel_id.count(id) == 0) {
        channel_id[id] = w.add_channel(c.topic, c.schema_id == 0 ? 0 : schema_id.at(c.schema_id),
                                       c.message_encoding, c.metadata);
      }
    }
    for (; metadata_done < reader.metadata().size(); ++metadata_done) {
      w.write_metadata(reader.metadata()[metadata_done]);
    }
    for (; attachments_done < reader.attachments().size(); ++attachments_done) {
      w.write_attachment(reader.attachments()[attachments_done]);
    }
  };
  while (more) {
    sync();
    w.write_message(channel_id.at(m.channel_id), m.sequence, m.log_time, m.publish_time, m.data);
    pull();
  }
  sync();
  w.close();
  drivers::mcap::ReadReport report = reader.report();
  if (!problem.empty()) {
    report.complete = false;
    report.problem = problem;
  }
  return report;
}

}  // namespace linetrack::firmware
