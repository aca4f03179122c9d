#pragma once
// The recording's format, shared by the recorder (recording.cpp) and the reader
// (recording_reader.cpp): the streams with their ros2msg schemas, and the CDR encoders and
// decoders whose field order those schemas spell out.

#include <array>
#include <string>
#include <vector>

#include "linetrack/drivers/mcap/cdr.hpp"
#include "linetrack/firmware/recording.hpp"

namespace linetrack::firmware::detail {

using drivers::mcap::CdrReader;
using drivers::mcap::CdrWriter;

struct Stream {
  const char* topic;
  const char* schema_name;
  const char* schema;
  /// The format version that brought it (2: the first read); older recordings lack it.
  int since_version = 2;
};

/// One channel per stream, in this order (StreamId indexes it).
extern const std::array<Stream, 13> kStreams;
enum class StreamId : std::uint8_t {
  kJoints,
  kFrame,
  kImage,
  kParams,
  kEvents,
  kSetpoint,
  kCycle,
  kTiming,
  kStats,
  kRobotClock,
  kPulse,
  kFeedforward,
  kFeedforwardCross,
};

/// The live view's own streams, after kStreams (their channel index: kStreams.size() + id).
extern const std::array<Stream, 3> kLiveStreams;
enum class LiveStreamId : std::uint8_t { kImage, kEstimate, kPathError };

std::string read_text(const std::string& file);
std::vector<std::uint8_t> bytes_of(const std::string& s);

template <class V>
void put_joints(CdrWriter& w, const V& q) {
  for (std::size_t j = 0; j < 6; ++j) {
    w.put<double>(q[j]);
  }
}
void put_vec(CdrWriter& w, const control::JointVector& q);
control::JointVector get_vec(CdrReader& r);
drivers::DriverStatus status_of(CdrReader& r);
void encode_cycle(CdrWriter& w, const rt::CycleRecord& c);
rt::CycleRecord decode_cycle(CdrReader& r);

}  // namespace linetrack::firmware::detail
