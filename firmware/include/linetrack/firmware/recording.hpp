#pragma once
/// @file
/// Recording of a run (`linetrack run --record FILE.mcap`) and loading it back for replay.
///
/// What is recorded, one MCAP channel per stream (ros2msg schemas, CDR encoding, so standard
/// viewers decode every channel; the images are sensor_msgs/msg/Image, mono8):
/// - inputs, what the loop read: `/robot/joints`, `/camera/frame` (the take and the rows read),
///   `/camera/image` (the rows read, stacked in call order, or the whole frame, with
///   `record.frames: full`),
///   `/loop/params` (the parameter set each cycle used), `/loop/events`
///   (start, hold, robot-held: what the session told the cycle besides step_rt);
/// - outputs, what it produced: `/robot/setpoint`, `/loop/cycle` (desired and commanded joints,
///   line points, row status, limiter report, ...), `/loop/timing`;
/// - `/robot/clock`: the robot's own clock of each joint sample that has one (RSI: the IPOC), the
///   receive stamp and the mapping's drift (format version 3; version 2 recordings lack it);
/// - `/camera/pulse`: for a frame tied to a trigger pulse, the loop tick of that pulse, the
///   frame's step (format version 4; older recordings lack it and replay as recorded: their
///   frames' steps came from the stamps);
/// - `/loop/feedforward`: the adaptive feedforward's model whenever the loop takes a new version
///   (format version 5), so that replay uses the same model at the same tick, and with it
///   `/loop/feedforward_cross`, a coupled model's cross weights (format version 7);
/// - `/recorder/stats`: drops of the recorder's rings (the loop never waits for the recorder
///   on the wall clock; a full ring drops, and the drop is recorded);
/// - attachments `config.yaml` and `feedforward.yaml` (the exact files), metadata `linetrack`
///   (format version, build version, the --set overrides, the frames mode).
///
/// The loop side (Recorder::*_rt) is RT-safe: fixed-size records into an SPSC ring, frame
/// pixels into a SlotRing; the recorder thread encodes and writes.
///
/// The live view (RecordingOptions::live) gets every one of these messages as they are encoded,
/// and three streams of its own (live_channels()): `/live/image` (every n-th frame, every k-th
/// row and column, the rows the loop read marked in red at both edges), `/adapt/estimate` (the
/// online adaptation's estimates with their standard errors) and, on the simulated cell only,
/// `/sim/path_error` (the truth, for evaluation: the controller never sees it). A recorder may
/// serve the live view alone (no file).

#include <atomic>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "linetrack/adapt/adaptation_thread.hpp"
#include "linetrack/drivers/mcap/mcap.hpp"
#include "linetrack/drivers/tap.hpp"
#include "linetrack/firmware/app_config.hpp"
#include "linetrack/firmware/live_server.hpp"
#include "linetrack/rt/cycle.hpp"
#include "linetrack/rt/slot_ring.hpp"
#include "linetrack/rt/spsc_ring.hpp"

namespace linetrack::firmware {

/// Recordings of another format version are refused by replay.
/// Version 2: with frames "rows" the image holds the rows read, stacked in call order.
/// Version 3: /robot/clock (the robot's own clock per joint sample).
/// Version 4: /camera/pulse (the pulse's loop tick of a triggered frame); 2 and 3 are read too.
/// Version 5: /loop/feedforward (the adaptive feedforward's models); 2 to 4 are read too.
/// Version 6: a cycle's row_status has 7 entries (glint, second_line); 2 to 5 are read too.
/// Version 7: /loop/feedforward_cross (the coupled feedforward's cross weights); 2 to 6 too.
inline constexpr const char* kRecordingFormatVersion = "7";
/// The build's version, recorded and compared by replay.
const char* build_version() noexcept;

/// What the session told the cycle besides step_rt, in order, before the step of its tick.
enum class LoopEventKind : std::uint8_t {
  kStart = 0,
  kHold = 1,
  kRobotHeld = 2,
  kTrack = 3,
  /// The robot sent nothing this cycle (Cycle::robot_silent_rt); in format version 3 on. The
  /// schema's comment still lists 0..3: its text is compared verbatim, and version 2 files
  /// carry that text.
  kRobotSilent = 4,
};
struct LoopEvent {
  LoopEventKind kind = LoopEventKind::kStart;
  control::JointVector q = control::JointVector::Zero();
  /// kStart: the stamp of step 0; kRobotHeld: the time the robot was held (skipped slots x
  /// period), by which the plan's epoch moves.
  std::int64_t epoch_ns = 0;
};
inline constexpr std::size_t kMaxEventsPerCycle = 4;

/// One cycle as the recorder gets it.
struct RecordedCycle {
  RecordedCycle() noexcept = default;
  RecordedCycle(const RecordedCycle&) noexcept = default;
  RecordedCycle& operator=(const RecordedCycle&) noexcept = default;
  ~RecordedCycle() = default;

  std::int64_t tick = 0;
  std::uint8_t events = 0;
  std::array<LoopEvent, kMaxEventsPerCycle> event{};
  control::CalibrationParams params;
  drivers::CycleIo io;
  bool pixels = false;  ///< this cycle's frame went to the frame ring
  rt::CycleRecord out;
  /// The adaptive feedforward's model, when this cycle took a new version (before its step).
  bool feedforward_changed = false;
  control::FeedforwardModel feedforward;
  std::int64_t compute_ns = 0;
  /// Set by push_rt: the rings' drop counts when this cycle was handed over, so the file says
  /// exactly before which recorded cycle a cycle or a frame went missing.
  std::uint64_t cycles_dropped_before = 0;
  std::uint64_t frames_dropped_before = 0;
  /// The simulated cell's true path error at this cycle (mm), for the live view only; NaN where
  /// there is no truth.
  double truth_path_error_mm = std::numeric_limits<double>::quiet_NaN();
  bool truth_evaluated = false;  ///< the cycle counts in the summary's path error
};

struct FrameHeader {
  std::int64_t tick = 0;
  std::int32_t width = 0;
  std::int32_t height = 0;
  /// Rows in the slot besides those read: 0 none, 1 all, k every k-th (the live view's image).
  std::int32_t view_stride = 0;
};

/// The live view's channels: the recording's streams (the same topics, schemas and encodings),
/// then /live/image, /adapt/estimate and /sim/path_error.
std::vector<LiveChannelSpec> live_channels();

struct RecordingOptions {
  std::string file;          ///< empty: no file (the live view alone)
  bool full_frames = false;  ///< whole frames instead of the rows the loop read
  /// Virtual clock: the session waits for ring space (simulated time stands still), so nothing
  /// is dropped. Wall clock: never waits, drops and counts.
  bool wait_for_space = true;
  std::string config_file;             ///< recorded as the attachment config.yaml
  std::vector<std::string> overrides;  ///< the --set arguments
  std::string command;                 ///< the command line, for the record
  /// The live view, fed every message (not owned); nullptr: none.
  LiveServer* live = nullptr;
  /// The live view's image: every n-th frame, every k-th row and column.
  std::size_t live_image_every = 10;
  int live_image_scale = 4;
};

class Recorder {
 public:
  /// Opens the file (if any) and starts the recorder thread. Throws std::runtime_error (file,
  /// config).
  Recorder(const RecordingOptions& options, const AppConfig& config);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  /// Loop side. A frame buffer for the next cycle's frame (empty when the ring is full).
  std::span<std::uint8_t> claim_frame_rt() noexcept;
  /// Loop side. Hands one cycle over (with its frame, if @p c.pixels). Never blocks unless
  /// wait_for_space (virtual clock only).
  void push_rt(RecordedCycle& c) noexcept;
  /// Loop side: which rows of the next frame go to the buffer besides those read: 1 all (full
  /// frames), k every k-th (the live view's image is due: live.image_scale), 0 none.
  [[nodiscard]] int frame_view_stride_rt() noexcept;
  /// Not the loop's thread: the adaptation's estimates for the live view (read by the recorder
  /// thread alone), nullptr to stop reading them. Once it returns the recorder thread no longer
  /// reads the previous buffer (a pass's end clears it before the buffer can go).
  void set_estimates(adapt::AdaptationThread::Estimates* estimates);

  /// Drains the rings, writes the summary and closes the file. Idempotent. Throws on I/O errors.
  void finish();
  [[nodiscard]] std::uint64_t cycles_written() const noexcept { return written_.load(); }
  [[nodiscard]] std::uint64_t cycles_dropped() const noexcept { return ring_->dropped(); }
  [[nodiscard]] std::uint64_t frames_dropped() const noexcept { return frames_.dropped(); }

 private:
  void run();
  void write(const RecordedCycle& c);
  void write_stats(std::int64_t tick, std::uint64_t cycles_dropped, std::uint64_t frames_dropped);
  /// One message of stream @p stream (kStreams, then the live view's) to the file and the view.
  void emit(std::size_t stream, std::uint64_t log_time, std::uint64_t publish_time,
            std::span<const std::uint8_t> head, std::span<const std::uint8_t> tail = {});
  /// The live view's own streams of cycle @p c (log time @p t).
  void publish_live(const RecordedCycle& c, std::uint64_t t);
  void publish_live_image(const RecordedCycle& c, const FrameHeader& h, const std::uint8_t* pixels);
  void open_file(const AppConfig& config);

  RecordingOptions options_;
  std::size_t frame_bytes_;
  std::unique_ptr<rt::SpscRing<RecordedCycle, 256>> ring_;
  rt::SlotRing<FrameHeader> frames_;
  rt::SlotRing<FrameHeader>::Slot* claimed_ = nullptr;
  std::unique_ptr<drivers::mcap::Writer> writer_;
  std::vector<std::uint16_t> channel_;   // by stream
  std::vector<std::uint32_t> sequence_;  // by stream
  std::mutex estimates_mutex_;           // set_estimates() against the recorder thread's read
  adapt::AdaptationThread::Estimates* estimates_ = nullptr;
  std::uint64_t estimates_sent_ = 0;
  int view_stride_ = 0;                   // loop side
  std::size_t frames_to_live_image_ = 0;  // loop side
  std::vector<std::uint8_t> live_image_;
  std::uint64_t live_frames_ = 0;  // whole frames seen, with full frames recorded
  std::vector<std::uint8_t> image_;
  std::uint32_t image_rows_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<std::uint64_t> written_{0};
  std::uint64_t stats_cycles_dropped_ = 0;
  std::uint64_t stats_frames_dropped_ = 0;
  std::uint64_t frames_missing_ = 0;
  std::int64_t last_tick_ = 0;
  std::string error_;
  bool finished_ = false;
  std::thread thread_;
};

}  // namespace linetrack::firmware
