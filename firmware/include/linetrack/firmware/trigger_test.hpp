#pragma once
/// @file
/// `linetrack trigger-test`: fires N triggers through the configured trigger (GPIO or
/// simulated) at the loop period and reports, per pulse, its planned instant, when it fired and
/// the strobe edge associated with it; and over all pulses the pulse lateness, the
/// trigger-to-strobe latency (p50/p99/max, jitter), the estimated constant offset with its
/// spread, and the lost and extra edges. With a camera (camera.driver aravis or v4l2, the
/// simulated cell served through the real stack when sim.gige / sim.v4l2 say so) it also takes
/// the frames as the loop would (once per slot, at its start) and reports per frame its trigger,
/// the camera's own stamp, the host arrival and the loop's take, and over all frames
/// trigger -> camera stamp, camera stamp -> arrival and arrival -> loop latency, the frames lost
/// (pulses without one) and extra, and, for served frames, whether each was tied to the pulse
/// whose tick it carries. The numbers are measured, never asserted against timing limits (that
/// is the rig's operator's call).

#include <cstddef>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include "linetrack/drivers/trigger/trigger.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::firmware {

struct LatencyStats {
  std::size_t count = 0;
  double p50_us = 0.0;
  double p99_us = 0.0;
  double max_us = 0.0;
  double mean_us = 0.0;
  double stddev_us = 0.0;  ///< the jitter
};

/// One frame the loop took in the test.
struct TriggerTestFrame {
  std::int64_t tick = -1;  ///< the slot its trigger stamp belongs to
  std::int64_t tag = -1;   ///< the tick a served frame carries (-1: none)
  drivers::FrameInfo info;
  std::chrono::nanoseconds taken{0};  ///< when the loop took it
};

struct TriggerTestCamera {
  std::string driver;
  std::vector<TriggerTestFrame> frames;
  std::vector<std::int64_t> lost_ticks;  ///< pulses (ticks 0..N-1) without a frame
  std::size_t extra = 0;  ///< frames before the first pulse, or a second one of a pulse
  std::size_t association_errors = 0;  ///< served frames tied to another tick than theirs
  LatencyStats trigger_to_camera;      ///< camera stamp - trigger
  LatencyStats camera_to_arrival;      ///< host arrival - camera stamp
  LatencyStats arrival_to_loop;        ///< taken - host arrival
  drivers::CameraStats stats;
  std::uint64_t served_frames = 0;
  std::uint64_t served_missed = 0;   ///< slots the served cell missed (late writer, no buffer)
  std::uint64_t served_skipped = 0;  ///< left out on purpose (sim.v4l2.skip_ticks)
  /// Trigger edges the served camera saw on its input line (GPIO mode; 0 otherwise).
  std::uint64_t served_triggers = 0;
};

struct TriggerTestReport {
  std::string driver;
  std::size_t requested = 0;
  std::vector<drivers::TriggerEvent> events;
  drivers::TriggerStats stats;
  LatencyStats pulse_lateness;     ///< fired - planned
  LatencyStats trigger_to_strobe;  ///< strobe - fired, over the associated pulses
  bool strobe_wired = false;
  std::optional<TriggerTestCamera> camera;
  /// The constant trigger -> exposure offset: from the strobe edges when wired, else from the
  /// camera's stamps (mean and its spread).
  double offset_estimate_us = 0.0;
  double offset_spread_us = 0.0;
  std::string offset_source;  ///< "strobe", "camera", "" (neither)
};

/// Runs the test; throws TriggerError or ConfigError at set-up.
TriggerTestReport run_trigger_test(const AppConfig& config, std::size_t count);

void print_trigger_test_text(std::ostream& os, const TriggerTestReport& r);
void print_trigger_test_json(std::ostream& os, const TriggerTestReport& r);

}  // namespace linetrack::firmware
