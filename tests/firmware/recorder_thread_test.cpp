// The recorder's two rings under load: the test thread plays the loop (wait_for_space, as on
// the virtual clock) while the recorder thread encodes and writes; everything read back must be
// exactly what went in, in order. Also built with ThreadSanitizer by scripts/test.sh.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "linetrack/firmware/recording.hpp"

namespace linetrack::firmware {
namespace {

std::uint8_t pixel(std::int64_t tick, int row, int col) {
  return static_cast<std::uint8_t>((tick * 31 + row * 7 + col) & 0xFF);
}

TEST(RecorderThread, EverythingHandedOverIsWrittenInOrder) {
  const char* env = std::getenv("LINETRACK_RECORDER_CYCLES");
  const std::int64_t n = env != nullptr ? std::atoll(env) : 600;
  const AppConfig c =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  RecordingOptions ro;
  ro.file = (std::filesystem::path(::testing::TempDir()) / "recorder_thread.mcap").string();
  ro.config_file = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  ro.wait_for_space = true;
  const int w = c.cycle.intrinsics.width_px;
  const int h = c.cycle.intrinsics.height_px;
  {
    Recorder rec(ro, c);
    auto cycle = std::make_unique<RecordedCycle>();
    for (std::int64_t k = 0; k < n; ++k) {
      *cycle = RecordedCycle{};
      cycle->tick = k;
      cycle->out.tick = k;
      cycle->out.stamp = k * c.cycle.period;
      cycle->out.q_command[3] = static_cast<double>(k) * 1e-3;
      cycle->io.joints_read = true;
      cycle->io.joints_status = drivers::DriverStatus::kOk;
      cycle->io.joints.position[1] = static_cast<double>(k);
      cycle->params.version = static_cast<std::uint64_t>(k / 10);
      const bool frame = k % 3 != 0;
      cycle->io.frame_taken = true;
      cycle->io.frame.status = frame ? drivers::DriverStatus::kOk : drivers::DriverStatus::kNoData;
      if (frame) {
        const std::span<std::uint8_t> buf = rec.claim_frame_rt();
        ASSERT_EQ(buf.size(), static_cast<std::size_t>(w * h));
        cycle->io.frame.info =
            drivers::FrameInfo{static_cast<std::uint64_t>(k), k * c.cycle.period, w, h};
        const int rows[2] = {static_cast<int>(k % h), static_cast<int>((k * 7 + 1) % h)};
        for (int r : rows) {
          for (int col = 0; col < w; ++col) {
            buf[static_cast<std::size_t>(r * w + col)] = pixel(k, r, col);
          }
          cycle->io.frame.rows[cycle->io.frame.rows_read++] = static_cast<std::int16_t>(r);
        }
        cycle->pixels = true;
      }
      rec.push_rt(*cycle);
    }
    rec.finish();
    EXPECT_EQ(rec.cycles_written(), static_cast<std::uint64_t>(n));
    EXPECT_EQ(rec.cycles_dropped(), 0U);
    EXPECT_EQ(rec.frames_dropped(), 0U);
  }
  const Recording back = load_recording(ro.file);
  ASSERT_EQ(back.cycles.size(), static_cast<std::size_t>(n));
  for (std::int64_t k = 0; k < n; ++k) {
    const Recording::Cycle& got = back.cycles[static_cast<std::size_t>(k)];
    ASSERT_EQ(got.rec.tick, k);
    ASSERT_EQ(got.rec.out.q_command[3], static_cast<double>(k) * 1e-3);
    ASSERT_EQ(got.rec.io.joints.position[1], static_cast<double>(k));
    ASSERT_EQ(got.rec.params.version, static_cast<std::uint64_t>(k / 10));
    ASSERT_EQ(got.rec.pixels, k % 3 != 0);
    if (got.rec.pixels) {
      ASSERT_EQ(got.pixels.size(), static_cast<std::size_t>(w * h));
      for (std::size_t i = 0; i < got.rec.io.frame.rows_read; ++i) {
        const int r = got.rec.io.frame.rows[i];
        for (int col = 0; col < w; col += 37) {
          ASSERT_EQ(got.pixels[static_cast<std::size_t>(r * w + col)], pixel(k, r, col))
              << "tick " << k << " row " << r;
        }
      }
      // A row the loop did not read is blank, whatever the slot held before.
      const int other = static_cast<int>((k + h / 2) % h);
      if (other != static_cast<int>(k % h) && other != static_cast<int>((k * 7 + 1) % h)) {
        ASSERT_EQ(got.pixels[static_cast<std::size_t>(other * w)], 0) << "tick " << k;
      }
    }
  }
  std::filesystem::remove(ro.file);
}

}  // namespace
}  // namespace linetrack::firmware
