// The recorder's two rings under load: the test thread plays the loop (wait_for_space, as on
// the virtual clock) while the recorder thread encodes and writes; everything read back must be
// exactly what went in, in order. Also built with ThreadSanitizer by scripts/test.sh.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "linetrack/firmware/recording.hpp"
#include "linetrack/firmware/recording_reader.hpp"

namespace linetrack::firmware {
namespace {

std::uint8_t pixel(std::int64_t tick, int row, int col) {
  return static_cast<std::uint8_t>((tick * 31 + row * 7 + col) & 0xFF);
}

struct Written {
  std::string file;
  int w = 0;
  int h = 0;
};

// Plays the loop for @p n cycles (wait_for_space, as on the virtual clock) against the recorder
// thread: every cycle a joint sample, a parameter set, two out of three a frame with two rows.
Written write_cycles(const std::string& name, std::int64_t n) {
  const AppConfig c =
      load_app_config(std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml", {});
  RecordingOptions ro;
  ro.file = (std::filesystem::path(::testing::TempDir()) / name).string();
  ro.config_file = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  ro.wait_for_space = true;
  const int w = c.cycle.intrinsics.width_px;
  const int h = c.cycle.intrinsics.height_px;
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
      EXPECT_EQ(buf.size(), static_cast<std::size_t>(w * h));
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
  return {ro.file, w, h};
}

/// Cycle @p k read back is exactly what write_cycles handed over.
void expect_cycle(const ReadCycle& got, std::int64_t k, int w, int h) {
  ASSERT_EQ(got.rec.tick, k);
  ASSERT_EQ(got.rec.out.q_command[3], static_cast<double>(k) * 1e-3);
  ASSERT_EQ(got.rec.io.joints.position[1], static_cast<double>(k));
  ASSERT_EQ(got.rec.params.version, static_cast<std::uint64_t>(k / 10));
  ASSERT_EQ(got.rec.pixels, k % 3 != 0);
  ASSERT_EQ(got.image, k % 3 != 0);
  if (got.image) {
    ASSERT_EQ(got.pixels.size(), static_cast<std::size_t>(w * h));
    for (std::size_t i = 0; i < got.rec.io.frame.rows_read; ++i) {
      const int r = got.rec.io.frame.rows[i];
      for (int col = 0; col < w; col += 37) {
        ASSERT_EQ(got.pixels[static_cast<std::size_t>(r * w + col)], pixel(k, r, col))
            << "tick " << k << " row " << r;
      }
    }
    // A row the loop did not read is blank, whatever the buffer held before (the streaming
    // reader reuses it: the rows of the cycle before must have been cleared).
    for (const std::int64_t before : {k - 1, k - 2, k + h / 2}) {
      for (const int other :
           {static_cast<int>(before % h), static_cast<int>((before * 7 + 1) % h)}) {
        if (other >= 0 && other != static_cast<int>(k % h) &&
            other != static_cast<int>((k * 7 + 1) % h)) {
          ASSERT_EQ(got.pixels[static_cast<std::size_t>(other * w)], 0)
              << "tick " << k << " row " << other;
        }
      }
    }
  }
}

TEST(RecorderThread, EverythingHandedOverIsWrittenInOrder) {
  const char* env = std::getenv("LINETRACK_RECORDER_CYCLES");
  const std::int64_t n = env != nullptr ? std::atoll(env) : 600;
  const Written f = write_cycles("recorder_thread.mcap", n);
  const Recording back = load_recording(f.file);
  ASSERT_EQ(back.cycles.size(), static_cast<std::size_t>(n));
  for (std::int64_t k = 0; k < n; ++k) {
    expect_cycle(back.cycles[static_cast<std::size_t>(k)], k, f.w, f.h);
  }
  std::filesystem::remove(f.file);
}

// Streamed, a recording costs the memory of its largest chunk, whatever its length: the
// reader's own high-water mark of buffered bytes is the same for a short file of a few chunks
// and a 20 times longer one (no clock involved), and every cycle of the long one comes back
// exactly.
TEST(RecordingStream, MemoryIsBoundedByTheLargestChunkNotTheLength) {
  const std::int64_t n_short = 1500;
  const std::int64_t n_long = 20 * n_short;
  const Written s = write_cycles("stream_short.mcap", n_short);
  const Written l = write_cycles("stream_long.mcap", n_long);
  auto stream = [](const Written& f, std::int64_t n) {
    RecordingReader in(f.file);
    ReadCycle c;
    std::int64_t k = 0;
    while (in.next(c)) {
      expect_cycle(c, k, f.w, f.h);
      if (::testing::Test::HasFatalFailure()) {
        return std::uint64_t{0};
      }
      ++k;
    }
    EXPECT_EQ(k, n);
    EXPECT_TRUE(in.mcap().report().complete);
    // About 400 cycles fill a 1 MiB chunk: several chunks even in the short file.
    EXPECT_GE(in.mcap().report().chunks, static_cast<std::uint64_t>(n) / 600);
    return in.mcap().buffered_high_water();
  };
  const std::uint64_t short_hw = stream(s, n_short);
  const std::uint64_t long_hw = stream(l, n_long);
  const auto long_bytes = std::filesystem::file_size(l.file);
  const std::uint64_t frame = static_cast<std::uint64_t>(l.w) * static_cast<std::uint64_t>(l.h);
  std::printf(
      "reader high water: %llu bytes (%lld cycles), %llu bytes (%lld cycles, file %llu "
      "bytes)\n",
      static_cast<unsigned long long>(short_hw), static_cast<long long>(n_short),
      static_cast<unsigned long long>(long_hw), static_cast<long long>(n_long),
      static_cast<unsigned long long>(long_bytes));
  // One chunk (1 MiB uncompressed, plus the message that crossed it) decompressed and its
  // compressed form: a few MB, not the file.
  EXPECT_LE(long_hw, short_hw + frame);
  EXPECT_LE(long_hw, 4U * 1024U * 1024U);
  // The long file decompresses to some 80 MB: held whole it would be 30 times the bound.
  std::uint64_t plain = 0;
  {
    drivers::mcap::Reader r(l.file);
    drivers::mcap::MessageView m;
    while (r.next(m)) {
      plain += m.data.size();
    }
  }
  EXPECT_GT(plain, 20 * long_hw);
  std::filesystem::remove(s.file);
  std::filesystem::remove(l.file);
}

}  // namespace
}  // namespace linetrack::firmware
