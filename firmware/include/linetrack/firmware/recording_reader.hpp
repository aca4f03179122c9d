#pragma once
/// @file
/// A recording read back (`linetrack replay`, `record-fix`, tests): as a stream, one cycle at a
/// time, so memory stays bounded by the file's largest chunk however long the recording
/// (RecordingReader); or whole, into memory (load_recording: short files and tests).
///
/// A recording of this format declares its channels, its `linetrack` metadata and its config
/// attachments before its first message (the recorder writes them at start, record-fix keeps
/// the order): RecordingReader checks them there, before any cycle is handed out.

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "linetrack/drivers/mcap/mcap.hpp"
#include "linetrack/firmware/recording.hpp"

namespace linetrack::firmware {

/// What a recording says about itself: its versions, the exact config files, the frames mode.
struct RecordingInfo {
  std::string file;
  std::string format_version;
  std::string build_version;
  std::string config_yaml;
  std::string feedforward_yaml;
  std::vector<std::string> overrides;
  bool full_frames = false;
};

/// One cycle read back: what the loop read and produced.
struct ReadCycle {
  RecordedCycle rec;
  bool have_out = false;
  /// The cycle recorded its frame's pixels: @p pixels holds them, width x height; with frames
  /// "rows" only the rows read, the others zero. Without, @p pixels is to be ignored (a
  /// buffer kept for the next cycle).
  bool image = false;
  std::vector<std::uint8_t> pixels;
  /// The recorder's drop counts as the file stood when this cycle began: a count above the
  /// previous cycle's says a cycle (or a frame) went missing before this one.
  std::uint64_t cycles_dropped_before = 0;
  std::uint64_t frames_dropped_before = 0;
  /// The cycle got a frame whose pixels the recording does not hold (a full frame ring).
  [[nodiscard]] bool frame_pixels_missing() const noexcept {
    return rec.io.frame.status == drivers::DriverStatus::kOk && !image;
  }
  /// Bookkeeping: the rows @p pixels holds (frames "rows"), zeroed again when the buffer is
  /// reused for the next cycle.
  std::vector<std::int16_t> pixel_rows;
};

class RecordingReader {
 public:
  /// Opens @p file and reads up to its first message: metadata, attachments and channels,
  /// checked against this build's format. Throws drivers::mcap::FormatError (bad file: names
  /// the record and offset, or the channel and message), ConfigError for another format version.
  explicit RecordingReader(const std::string& file);
  /// The same over an open reader (tests, the fuzzer), which must outlive this one.
  RecordingReader(drivers::mcap::Reader& reader, std::string file);
  ~RecordingReader();
  RecordingReader(const RecordingReader&) = delete;
  RecordingReader& operator=(const RecordingReader&) = delete;

  [[nodiscard]] const RecordingInfo& info() const noexcept { return info_; }
  /// The next whole cycle into @p c, whose buffers are reused. False at the end; a last cycle
  /// cut off before its outputs (a recording recovered by record-fix) is not returned
  /// (incomplete_tail()). Throws drivers::mcap::FormatError.
  bool next(ReadCycle& c);

  /// Drops the recorder counted while recording (its last report so far; final at the end).
  [[nodiscard]] std::uint64_t cycles_dropped() const noexcept { return cycles_dropped_; }
  [[nodiscard]] std::uint64_t frames_dropped() const noexcept { return frames_dropped_; }
  [[nodiscard]] bool incomplete_tail() const noexcept { return incomplete_tail_; }
  [[nodiscard]] const drivers::mcap::Reader& mcap() const noexcept { return reader_; }

 private:
  struct Context;
  void read_info();
  int stream_of(std::uint16_t channel);
  void decode(int stream, const drivers::mcap::MessageView& m);
  void start_cycle(std::int64_t tick);

  std::unique_ptr<drivers::mcap::Reader> owned_;
  drivers::mcap::Reader& reader_;
  RecordingInfo info_;
  std::vector<std::int8_t> stream_of_channel_;  // channel id -> stream index, -1 unknown yet
  drivers::mcap::MessageView held_;             // read, belongs to the next cycle
  bool have_held_ = false;
  ReadCycle cur_;
  bool have_cur_ = false;
  std::uint64_t cycles_dropped_ = 0;
  std::uint64_t frames_dropped_ = 0;
  bool incomplete_tail_ = false;
};

/// A recording read whole, into memory: the info, every cycle, the recorder's drops.
struct Recording : RecordingInfo {
  using Cycle = ReadCycle;
  std::vector<Cycle> cycles;
  std::uint64_t cycles_dropped = 0;  ///< by the recorder while recording
  std::uint64_t frames_dropped = 0;
  bool incomplete_tail = false;  ///< the last cycle was cut off (not replayed)
};

/// Reads @p file whole. Throws as RecordingReader does. Memory grows with the file: replay
/// and record-fix stream instead.
Recording load_recording(const std::string& file);
/// The same from an open reader (tests, the fuzzer); @p file names it in messages.
Recording load_recording(drivers::mcap::Reader& reader, const std::string& file);

/// `linetrack record-fix`: copies everything before the first damage of @p in into a complete
/// file @p out, streaming (memory bounded by the largest chunk). Returns the read report of @p in.
drivers::mcap::ReadReport fix_recording(const std::string& in, const std::string& out);

}  // namespace linetrack::firmware
