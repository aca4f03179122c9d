#include "linetrack/drivers/sim/sim_cell.hpp"

#include <gtest/gtest.h>

#include <vector>

#include "linetrack/drivers/camera/frame_tag.hpp"
#include "linetrack/drivers/sim/frame_renderer.hpp"
#include "linetrack/drivers/sim/gige_sim_camera.hpp"
#include "linetrack/drivers/trigger/sim_trigger.hpp"
#include "linetrack/firmware/app_config.hpp"

namespace linetrack::drivers::sim {
namespace {

firmware::AppConfig paper_config(const std::vector<std::string>& overrides = {}) {
  return firmware::load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml",
                                   overrides);
}

TEST(LineCurve, PassesThroughItsPointsAndMeasuresDistance) {
  const std::vector<std::array<double, 2>> pts{{0.0, 0.0}, {0.1, 0.02}, {0.2, -0.01}, {0.4, 0.0}};
  const LineCurve c(pts);
  for (const auto& p : pts) {
    EXPECT_NEAR(c.y_rt(p[0]), p[1], 1e-12);
  }
  // A point straight above a locally straight part: distance = offset * cos(slope angle).
  const double x = 0.3;
  const double d = c.signed_distance_rt(x, c.y_rt(x) + 0.001);
  const double slope = c.slope_rt(x);
  EXPECT_NEAR(d, 0.001 / std::sqrt(1.0 + slope * slope), 2e-6);
  EXPECT_LT(c.signed_distance_rt(x, c.y_rt(x) - 0.001), 0.0);
}

TEST(JointDynamics, DeadTimeAndUnitGain) {
  JointDynamicsConfig cfg;
  cfg.dead_time_steps = 3;
  cfg.bandwidth_hz = 4.0;
  cfg.damping = 0.8;
  JointDynamics j(cfg, 0.01, 10);
  j.reset(0.0);
  std::vector<double> y;
  for (int k = 0; k < 300; ++k) {
    j.command(1.0);  // a step commanded at k = 0
    j.begin_cycle();
    for (int s = 0; s < 10; ++s) {
      j.substep();
    }
    y.push_back(j.position());
  }
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(y[static_cast<std::size_t>(k)], 0.0) << "moved during the dead time, k=" << k;
  }
  EXPECT_GT(y[3], 0.0);
  EXPECT_NEAR(y.back(), 1.0, 1e-9);
}

TEST(SimCell, LazyRowsEqualTheFullFrame) {
  const firmware::AppConfig c = paper_config({"sim.camera.motion_blur_samples=4"});
  const control::JointVector q0 = firmware::start_joints(c);
  SimCell a(c.sim, q0);
  SimCell b(c.sim, q0);
  for (int k = 0; k < 3; ++k) {
    a.advance_rt();
    b.advance_rt();
  }
  FrameInfo fa;
  FrameInfo fb;
  ASSERT_EQ(a.camera().try_take_frame_rt(fa), DriverStatus::kOk);
  ASSERT_EQ(b.camera().try_take_frame_rt(fb), DriverStatus::kOk);
  EXPECT_EQ(fa.frame_id, fb.frame_id);
  // a: every row top to bottom (the full frame); b: a few rows in another order.
  std::vector<std::vector<std::uint8_t>> full;
  for (int r = 0; r < fa.height; ++r) {
    const auto px = a.camera().row_rt(r);
    full.emplace_back(px.begin(), px.end());
  }
  for (int r : {500, 287, 13, 288, 575, 0}) {
    const auto px = b.camera().row_rt(r);
    ASSERT_EQ(std::vector<std::uint8_t>(px.begin(), px.end()), full[static_cast<std::size_t>(r)])
        << "row " << r;
  }
  EXPECT_TRUE(b.camera().row_rt(fa.height).empty());
  // The frame is not offered twice.
  EXPECT_EQ(a.camera().try_take_frame_rt(fa), DriverStatus::kNoData);
}

TEST(SimCell, ACameraEveryFifthCycleIsTriggeredOnTicksOfItsGridOnly) {
  const firmware::AppConfig c =
      paper_config({"camera.every_cycles=5", "vision.lookahead_steps=1", "identify.future_taps=4",
                    "adapt.rotation.min_equations=10"});
  const control::JointVector q0 = firmware::start_joints(c);
  SimCell cell(c.sim, q0);
  std::vector<std::uint64_t> ids;
  std::vector<std::int64_t> taken_at;
  for (std::int64_t k = 0; k < 40; ++k) {
    FrameInfo f;
    if (cell.camera().try_take_frame_rt(f) == DriverStatus::kOk) {
      ids.push_back(f.frame_id);
      taken_at.push_back(k);
    }
    cell.advance_rt();
  }
  // latency_steps 1 (sim-paper): the frame of tick 5m is there at tick 5m + 1, once.
  EXPECT_EQ(ids, (std::vector<std::uint64_t>{0, 5, 10, 15, 20, 25, 30, 35}));
  EXPECT_EQ(taken_at, (std::vector<std::int64_t>{1, 6, 11, 16, 21, 26, 31, 36}));
}

// A cell camera exposed by the trigger's pulses: exposed at the strobe edge (plus the true time
// offset), stamped with it, there latency_steps after the pulse. The same pixels as the cell's
// own camera whose true time offset is the strobe delay: the exposure is where the strobe says.
TEST(SimCell, ATriggeredCameraExposesAtTheStrobeAndStampsTheFrameWithIt) {
  class CellClock final : public Clock {
   public:
    std::chrono::nanoseconds t{0};
    [[nodiscard]] std::chrono::nanoseconds now() const noexcept override { return t; }
  };
  const firmware::AppConfig c = paper_config();
  const firmware::AppConfig shifted = paper_config({"sim.truth.time_offset_s=0.0015"});
  const control::JointVector q0 = firmware::start_joints(c);
  SimCell triggered(c.sim, q0);
  SimCell own(shifted.sim, q0);
  SimCell plain(c.sim, q0);  // the peer that must differ: no strobe delay
  CellClock clock;
  SimTriggerConfig tc;
  tc.strobe_delay = std::chrono::microseconds(1500);
  tc.strobe_jitter = std::chrono::nanoseconds(0);
  tc.strobe_window = std::chrono::milliseconds(5);
  SimTrigger trigger(tc, clock);
  triggered.set_trigger(&trigger);
  const std::chrono::nanoseconds epoch = std::chrono::seconds(3);
  triggered.set_epoch(epoch);
  own.set_epoch(epoch);
  plain.set_epoch(epoch);
  trigger.start(CycleGrid{epoch, c.cycle.period, 0.0}, 1);
  // Both arms move the same way: a joint ramp.
  control::JointVector q = q0;
  int compared = 0;
  int differ_from_plain = 0;
  for (std::int64_t k = 0; k < 30; ++k) {
    clock.t = epoch + k * c.cycle.period;
    FrameInfo a;
    FrameInfo b;
    const DriverStatus sa = triggered.camera().try_take_frame_rt(a);
    const DriverStatus sb = own.camera().try_take_frame_rt(b);
    FrameInfo p;
    const DriverStatus sp_status = plain.camera().try_take_frame_rt(p);
    ASSERT_EQ(sa, sb) << k;
    ASSERT_EQ(sa, sp_status) << k;
    if (sa == DriverStatus::kOk) {
      EXPECT_EQ(a.frame_id, b.frame_id);
      EXPECT_EQ(static_cast<std::int64_t>(a.frame_id), k - 1);  // latency_steps 1
      EXPECT_EQ(a.trigger_stamp, epoch + (k - 1) * c.cycle.period + tc.strobe_delay);
      bool differs = false;
      for (int r : {0, 100, 287, 575}) {
        const auto pa = triggered.camera().row_rt(r);
        const auto pb = own.camera().row_rt(r);
        const auto pp = plain.camera().row_rt(r);
        const std::vector<std::uint8_t> va(pa.begin(), pa.end());
        ASSERT_EQ(va, std::vector<std::uint8_t>(pb.begin(), pb.end()))
            << "frame " << a.frame_id << " row " << r;
        differs = differs || va != std::vector<std::uint8_t>(pp.begin(), pp.end());
      }
      ++compared;
      differ_from_plain += differs ? 1 : 0;
    }
    q[0] += 0.004;
    drivers::JointSetpoint sp;
    for (std::size_t j = 0; j < 6; ++j) {
      sp.position[j] = q[static_cast<Eigen::Index>(j)];
    }
    (void)triggered.robot().send_setpoint_rt(sp);
    (void)own.robot().send_setpoint_rt(sp);
    (void)plain.robot().send_setpoint_rt(sp);
    triggered.advance_rt();
    own.advance_rt();
    plain.advance_rt();
  }
  EXPECT_GE(compared, 25);
  EXPECT_EQ(triggered.stats().frames_triggered, static_cast<std::uint64_t>(compared));
  // The arm moved within the strobe's 1.5 ms: the frames exposed at the pulse itself differ.
  EXPECT_GE(differ_from_plain, compared / 2);
}

// The frame a served camera renders when its trigger comes exactly at a slot's instant is the
// frame the cell's own camera gives for that slot (same poses, renderer and noise); before the
// arm has moved past the exposure there is nothing to render, and an exposure older than the
// feed keeps is refused.
TEST(SimCell, TheServedFrameOfASlotIsTheCellsOwnFrame) {
  const firmware::AppConfig c = paper_config({"sim.camera.motion_blur_samples=4"});
  const control::JointVector q0 = firmware::start_joints(c);
  SimCell own(c.sim, q0);
  SimCell served(c.sim, q0);
  served.enable_exposure_feed();
  const std::chrono::nanoseconds epoch = std::chrono::seconds(1000);
  own.set_epoch(epoch);
  served.set_epoch(epoch);
  FrameRenderer renderer(served);
  const auto w = static_cast<std::size_t>(c.sim.intrinsics.width_px);
  const auto h = static_cast<std::size_t>(c.sim.intrinsics.height_px);
  std::vector<std::uint8_t> image(w * h, 0);
  const std::chrono::nanoseconds slot2 = epoch + 2 * c.sim.period;
  // Nothing published past slot 2's exposure yet: the render gives up at its deadline.
  EXPECT_FALSE(renderer.render(slot2, 2, image, std::chrono::nanoseconds(0)));
  for (int k = 0; k < 3; ++k) {
    own.advance_rt();
    served.advance_rt();
  }
  EXPECT_EQ(renderer.tick_at(slot2 + std::chrono::milliseconds(3), std::chrono::nanoseconds(0)), 2);
  ASSERT_TRUE(renderer.render(slot2, 2, image, std::chrono::nanoseconds(0)));
  FrameInfo f;
  ASSERT_EQ(own.camera().try_take_frame_rt(f), DriverStatus::kOk);  // slot 2's frame
  ASSERT_EQ(f.frame_id, 2U);
  for (int r : {0, 13, 287, 288, 575}) {
    const auto px = own.camera().row_rt(r);
    ASSERT_EQ(std::vector<std::uint8_t>(px.begin(), px.end()),
              std::vector<std::uint8_t>(image.begin() + static_cast<std::ptrdiff_t>(r * w),
                                        image.begin() + static_cast<std::ptrdiff_t>((r + 1) * w)))
        << "row " << r;
  }
  write_frame_tag(image, 2);
  EXPECT_EQ(read_frame_tag(std::span<const std::uint8_t>(image.data(), w)), 2);
  EXPECT_EQ(read_frame_tag(own.camera().row_rt(0)), -1);  // the cell's own frames carry none
  for (int k = 0; k < 10; ++k) {
    served.advance_rt();
  }
  EXPECT_FALSE(renderer.render(slot2, 2, image, std::chrono::nanoseconds(0)));  // gone
}

// Aravis' fake camera is started only in a private network namespace with loopback alone.
TEST(GigeSimCamera, RefusesToStartWhereARealNetworkIsUp) {
  const std::string up = non_loopback_interfaces_up();
  if (up.empty()) {
    GTEST_SKIP() << "only loopback here: nothing to refuse";
  }
  const firmware::AppConfig c = paper_config();
  SimCell cell(c.sim, firmware::start_joints(c));
  try {
    GigeSimCamera cam(cell, GigeSimCameraConfig{});
    FAIL() << "started with " << up << " up";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("unshare -n"), std::string::npos) << e.what();
  }
}

TEST(SimCell, EncodersAreQuantisedAndTheTruthStaysHidden) {
  const firmware::AppConfig c = paper_config({"sim.robot.encoder_noise_rad=0"});
  const control::JointVector q0 = firmware::start_joints(c);
  SimCell cell(c.sim, q0);
  cell.advance_rt();
  JointSample s;
  ASSERT_EQ(cell.robot().read_joints_rt(s), DriverStatus::kOk);
  const double step = 2.0 * M_PI / c.sim.encoder_counts_per_rev;
  for (std::size_t j = 0; j < 6; ++j) {
    const double counts = s.position[j] / step;
    EXPECT_NEAR(counts, std::round(counts), 1e-6);
    EXPECT_LE(std::abs(s.position[j] - cell.true_joints()[static_cast<Eigen::Index>(j)]), step);
  }
}

TEST(SimCell, CountsSetpointsThatBreakLimits) {
  const firmware::AppConfig c = paper_config();
  const control::JointVector q0 = firmware::start_joints(c);
  SimCell cell(c.sim, q0);
  JointSetpoint sp;
  for (std::size_t j = 0; j < 6; ++j) {
    sp.position[j] = q0[static_cast<Eigen::Index>(j)];
  }
  sp.position[0] += 0.5;  // 25 rad/s in one 20 ms step
  cell.robot().send_setpoint_rt(sp);
  cell.advance_rt();
  EXPECT_GE(cell.stats().velocity_limit_violations, 1U);
  cell.advance_rt();  // no setpoint this cycle
  EXPECT_EQ(cell.stats().missing_setpoints, 1U);
}

}  // namespace
}  // namespace linetrack::drivers::sim
