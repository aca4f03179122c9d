#include "linetrack/firmware/trigger_test.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <nlohmann/json.hpp>
#include <ostream>

#include "camera_rig.hpp"
#include "linetrack/drivers/camera/frame_tag.hpp"
#include "linetrack/drivers/clock.hpp"
#include "linetrack/drivers/sim/sim_cell.hpp"
#include "linetrack/drivers/trigger/gpiod_trigger.hpp"
#include "linetrack/drivers/trigger/sim_trigger.hpp"
#include "linetrack/rt/executive.hpp"

namespace linetrack::firmware {
namespace {

LatencyStats stats_of(std::vector<double> us) {
  LatencyStats s;
  s.count = us.size();
  if (us.empty()) {
    return s;
  }
  std::sort(us.begin(), us.end());
  const auto at = [&](double q) {
    return us[std::min(us.size() - 1,
                       static_cast<std::size_t>(q * static_cast<double>(us.size())))];
  };
  s.p50_us = at(0.5);
  s.p99_us = at(0.99);
  s.max_us = us.back();
  double sum = 0.0;
  for (const double v : us) {
    sum += v;
  }
  s.mean_us = sum / static_cast<double>(us.size());
  double sq = 0.0;
  for (const double v : us) {
    sq += (v - s.mean_us) * (v - s.mean_us);
  }
  s.stddev_us = us.size() > 1 ? std::sqrt(sq / static_cast<double>(us.size() - 1)) : 0.0;
  return s;
}

double us_of(std::chrono::nanoseconds d) { return static_cast<double>(d.count()) * 1e-3; }

nlohmann::json json_of(const LatencyStats& s) {
  return {{"count", s.count},   {"p50_us", s.p50_us},   {"p99_us", s.p99_us},
          {"max_us", s.max_us}, {"mean_us", s.mean_us}, {"stddev_us", s.stddev_us}};
}

}  // namespace

TriggerTestReport run_trigger_test(const AppConfig& config, std::size_t count) {
  const drivers::MonotonicClock clock;
  std::unique_ptr<drivers::Trigger> trigger;
  TriggerTestReport r;
  r.requested = count;
  if (config.trigger.kind == TriggerKind::kGpiod) {
    trigger = std::make_unique<drivers::GpiodTrigger>(config.trigger.gpiod);
    r.driver = "gpiod " + config.trigger.gpiod.chip + " line " +
               std::to_string(config.trigger.gpiod.output_line);
    r.strobe_wired = config.trigger.gpiod.strobe_line >= 0;
  } else {
    trigger = std::make_unique<drivers::SimTrigger>(config.trigger.sim, clock);
    r.driver = "sim";
    r.strobe_wired = config.trigger.sim.strobe_wired;
  }
  const std::chrono::nanoseconds period = config.cycle.period;
  // A camera: the simulated cell stands at the start pose (served through the real stack when
  // configured); the camera starts on the same grid as the trigger.
  std::unique_ptr<drivers::sim::SimCell> cell;
  std::unique_ptr<CameraRig> rig;
  if (config.camera.kind != CameraKind::kSim) {
    cell = std::make_unique<drivers::sim::SimCell>(config.sim, start_joints(config));
    rig = make_camera_rig(config, *cell);
    r.camera = TriggerTestCamera{};
    r.camera->driver = (config.camera.kind == CameraKind::kAravis ? "aravis " : "v4l2 ") +
                       (config.camera.kind == CameraKind::kAravis ? config.camera.aravis.device
                                                                  : config.camera.v4l2.device);
  }
  const std::chrono::nanoseconds epoch =
      clock.now() + (rig ? std::chrono::nanoseconds(std::chrono::milliseconds(300)) : period);
  if (cell) {
    cell->set_epoch(epoch);
  }
  if (rig && rig->tied) {
    rig->tied->set_trigger(trigger.get());
  }
  trigger->start(drivers::CycleGrid{epoch, period, 0.0}, 1);
  if (rig) {
    rig->start(epoch, period);
  }
  r.events.reserve(count);
  if (r.camera) {
    r.camera->frames.reserve(count + 16);
  }
  const std::chrono::nanoseconds offset = config.trigger.gpiod.offset;
  // The taking thread is scheduled as the loop would be (loop.priority, mlockall; best effort):
  // a frame it takes a slot late is measured as the loop's latency, not the test's.
  (void)rt::prepare_loop_thread(config.executive);
  // Poll once per period, at each slot's start (as the loop's cycle does), until all N pulses are
  // complete or well past their time; a frame comes within a few periods.
  const auto give_up = epoch + static_cast<std::int64_t>(count + 10) * period;
  const std::int64_t last_slot = static_cast<std::int64_t>(count) + 4;
  for (std::int64_t k = 1;
       (r.events.size() < count || (rig && k <= last_slot)) && clock.now() < give_up; ++k) {
    drivers::sleep_until_monotonic(epoch + k * period);
    const std::chrono::nanoseconds now = clock.now();
    if (cell) {
      while (cell->tick() <= k) {
        cell->advance_rt();  // the arm holds its pose; the cell's time runs on
      }
    }
    drivers::TriggerEvent e;
    if (rig && rig->tied) {
      // camera.triggered: the camera's frames are tied by the pulses, which the tie takes.
      rig->tied->poll_trigger_rt();
      while (r.events.size() < count &&
             rig->tied->try_take_pulse_rt(e) == drivers::DriverStatus::kOk) {
        r.events.push_back(e);
      }
    }
    while (r.events.size() < count && trigger->try_take_rt(e) == drivers::DriverStatus::kOk) {
      r.events.push_back(e);
    }
    drivers::FrameInfo info;
    if (rig && rig->loop->try_take_frame_rt(info) == drivers::DriverStatus::kOk) {
      TriggerTestFrame f;
      f.info = info;
      f.taken = now;
      const std::chrono::nanoseconds t = info.trigger_stamp - epoch - offset;
      f.tick = (t + period / 2) / period;
      if (rig->server || rig->v4l2_output) {
        f.tag = drivers::read_frame_tag(rig->loop->row_rt(0));
      }
      // Frames of slots after the N pulses (a software trigger fires on) are not the test's.
      if (f.tick < static_cast<std::int64_t>(count)) {
        r.camera->frames.push_back(f);
      }
    }
  }
  trigger->stop();
  if (rig) {
    rig->stop();
  }
  r.stats = trigger->stats();
  std::vector<double> late;
  std::vector<double> strobe;
  for (const auto& e : r.events) {
    late.push_back(us_of(e.fired - e.planned));
    if (e.has_strobe) {
      strobe.push_back(us_of(e.strobe - e.fired));
    }
  }
  r.pulse_lateness = stats_of(late);
  r.trigger_to_strobe = stats_of(strobe);
  if (r.strobe_wired && !strobe.empty()) {
    r.offset_source = "strobe";
    r.offset_estimate_us = r.trigger_to_strobe.mean_us;
    r.offset_spread_us = r.trigger_to_strobe.stddev_us;
  }
  if (r.camera) {
    TriggerTestCamera& c = *r.camera;
    c.stats = rig->stats();
    if (rig->server) {
      const auto g = rig->server->stats();
      c.served_frames = g.frames;
      c.served_missed = g.blank;
    }
    if (rig->v4l2_output) {
      const auto o = rig->v4l2_output->stats();
      c.served_frames = o.frames;
      c.served_missed = o.late + o.no_buffer + o.blank;
      c.served_skipped = o.skipped;
      c.served_triggers = o.triggers;
    }
    // The trigger of a frame: the pulse of its tick when one was fired, else the driver's own
    // trigger stamp (software trigger).
    std::vector<const drivers::TriggerEvent*> pulse(count, nullptr);
    for (const auto& e : r.events) {
      if (e.tick >= 0 && static_cast<std::size_t>(e.tick) < count) {
        pulse[static_cast<std::size_t>(e.tick)] = &e;
      }
    }
    std::vector<int> seen(count, 0);
    std::vector<double> to_cam;
    std::vector<double> to_arrival;
    std::vector<double> to_loop;
    for (const TriggerTestFrame& f : c.frames) {
      const bool in_run = f.tick >= 0;
      if (!in_run || seen[static_cast<std::size_t>(f.tick)]++ > 0) {
        ++c.extra;
      }
      if (f.tag >= 0 && f.tag != f.tick) {
        ++c.association_errors;
      }
      const drivers::TriggerEvent* p = in_run ? pulse[static_cast<std::size_t>(f.tick)] : nullptr;
      const std::chrono::nanoseconds trig = p != nullptr ? p->fired : f.info.trigger_stamp;
      if (f.info.device_mono.count() != 0) {
        to_cam.push_back(us_of(f.info.device_mono - trig));
        if (f.info.host_stamp.count() != 0) {
          to_arrival.push_back(us_of(f.info.host_stamp - f.info.device_mono));
        }
      }
      if (f.info.host_stamp.count() != 0) {
        to_loop.push_back(us_of(f.taken - f.info.host_stamp));
      }
    }
    for (std::size_t k = 0; k < count; ++k) {
      if (seen[k] == 0) {
        c.lost_ticks.push_back(static_cast<std::int64_t>(k));
      }
    }
    c.trigger_to_camera = stats_of(to_cam);
    c.camera_to_arrival = stats_of(to_arrival);
    c.arrival_to_loop = stats_of(to_loop);
    if (r.offset_source.empty() && !to_cam.empty()) {
      r.offset_source = "camera";
      r.offset_estimate_us = c.trigger_to_camera.mean_us;
      r.offset_spread_us = c.trigger_to_camera.stddev_us;
    }
  }
  return r;
}

void print_trigger_test_text(std::ostream& os, const TriggerTestReport& r) {
  const auto line = [&](const char* name, const LatencyStats& s) {
    os << "  " << name << ": p50 " << s.p50_us << " us, p99 " << s.p99_us << " us, max " << s.max_us
       << " us, jitter (std) " << s.stddev_us << " us over " << s.count << "\n";
  };
  os << "trigger-test: " << r.events.size() << " of " << r.requested << " pulses on " << r.driver
     << "\n";
  line("pulse lateness (fired - planned)", r.pulse_lateness);
  if (r.strobe_wired) {
    line("trigger -> strobe", r.trigger_to_strobe);
  } else {
    os << "  strobe not wired\n";
  }
  if (r.camera) {
    const TriggerTestCamera& c = *r.camera;
    os << "  camera " << c.driver << ": " << c.frames.size() << " frames taken, "
       << c.lost_ticks.size() << " lost, " << c.extra << " extra; " << c.association_errors
       << " tied to another pulse than the one they carry\n";
    line("trigger -> camera stamp", c.trigger_to_camera);
    line("camera stamp -> arrival", c.camera_to_arrival);
    line("arrival -> loop", c.arrival_to_loop);
    const auto& k = c.stats;
    os << "  camera counters: complete " << k.frames << ", incomplete " << k.incomplete
       << ", timed out " << k.timeouts << ", dropped " << k.dropped << ", repeated " << k.repeated
       << ", skipped " << k.skipped << ", late " << k.late << ", overwritten by a newer one before "
       << "the slot's take " << k.overwritten << ", not tied (camera stamp outside "
       << "camera.max_stamp_error_s of every trigger) " << k.stamp_rejected << "\n";
    if (c.served_frames > 0) {
      os << "  served cell: " << c.served_frames << " frames, " << c.served_missed << " missed, "
         << c.served_skipped << " left out on purpose, " << c.served_triggers
         << " trigger edges seen on its input\n";
    }
    if (!c.lost_ticks.empty()) {
      os << "  lost frames at ticks";
      for (const std::int64_t t : c.lost_ticks) {
        os << " " << t;
      }
      os << "\n";
    }
  }
  if (!r.offset_source.empty()) {
    os << "  estimated constant trigger -> exposure offset (" << r.offset_source
       << "): " << r.offset_estimate_us << " us +- " << r.offset_spread_us << " us\n";
  }
  const auto& s = r.stats;
  os << "  edges " << s.edges << ", associated " << s.associated << ", missing " << s.missing_edges
     << ", extra " << s.extra_edges << ", late pulses " << s.late_pulses << ", dropped "
     << s.dropped << "\n";
  for (const auto& e : r.events) {
    if (r.strobe_wired && !e.has_strobe) {
      os << "  missing strobe edge for pulse " << e.tick << "\n";
    }
  }
}

void print_trigger_test_json(std::ostream& os, const TriggerTestReport& r) {
  nlohmann::json events = nlohmann::json::array();
  for (const auto& e : r.events) {
    events.push_back({{"tick", e.tick},
                      {"planned_ns", e.planned.count()},
                      {"fired_ns", e.fired.count()},
                      {"strobe_ns", e.has_strobe ? nlohmann::json(e.strobe.count()) : nullptr}});
  }
  const auto& s = r.stats;
  nlohmann::json j = {{"driver", r.driver},
                      {"requested", r.requested},
                      {"pulses", r.events.size()},
                      {"strobe_wired", r.strobe_wired},
                      {"pulse_lateness", json_of(r.pulse_lateness)},
                      {"trigger_to_strobe", json_of(r.trigger_to_strobe)},
                      {"offset_estimate_us", r.offset_estimate_us},
                      {"offset_spread_us", r.offset_spread_us},
                      {"offset_source", r.offset_source},
                      {"edges", s.edges},
                      {"associated", s.associated},
                      {"missing_edges", s.missing_edges},
                      {"extra_edges", s.extra_edges},
                      {"late_pulses", s.late_pulses},
                      {"dropped", s.dropped},
                      {"events", events}};
  if (r.camera) {
    const TriggerTestCamera& c = *r.camera;
    nlohmann::json frames = nlohmann::json::array();
    for (const TriggerTestFrame& f : c.frames) {
      frames.push_back({{"tick", f.tick},
                        {"tag", f.tag},
                        {"frame_id", f.info.frame_id},
                        {"trigger_ns", f.info.trigger_stamp.count()},
                        {"camera_ns", f.info.device_mono.count()},
                        {"arrival_ns", f.info.host_stamp.count()},
                        {"taken_ns", f.taken.count()}});
    }
    const auto& k = c.stats;
    j["camera"] = {{"driver", c.driver},
                   {"frames", c.frames.size()},
                   {"lost_ticks", c.lost_ticks},
                   {"extra", c.extra},
                   {"association_errors", c.association_errors},
                   {"trigger_to_camera", json_of(c.trigger_to_camera)},
                   {"camera_to_arrival", json_of(c.camera_to_arrival)},
                   {"arrival_to_loop", json_of(c.arrival_to_loop)},
                   {"complete", k.frames},
                   {"incomplete", k.incomplete},
                   {"timeouts", k.timeouts},
                   {"dropped", k.dropped},
                   {"repeated", k.repeated},
                   {"skipped", k.skipped},
                   {"late", k.late},
                   {"stamp_rejected", k.stamp_rejected},
                   {"overwritten", k.overwritten},
                   {"max_stamp_error_ns", k.max_stamp_error_ns},
                   {"served_frames", c.served_frames},
                   {"served_missed", c.served_missed},
                   {"served_skipped", c.served_skipped},
                   {"served_triggers", c.served_triggers},
                   {"frame_list", frames}};
  }
  os << j.dump() << "\n";
}

}  // namespace linetrack::firmware
