// DoubleBuffer: single-threaded contract tests, and two-thread stress tests meant for
// ThreadSanitizer. The number of reads is LINETRACK_STRESS_HANDOFFS (default 10^7); the writer
// publishes at least a tenth as many versions.
#include "linetrack/rt/double_buffer.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>

namespace linetrack::rt {
namespace {

std::uint64_t stress_handoffs() {
  const char* s = std::getenv("LINETRACK_STRESS_HANDOFFS");
  const std::uint64_t n = s != nullptr ? std::stoull(s) : 10'000'000;
  return n == 0 ? 1 : n;
}

// A stand-in parameter set: every field derives from version, so a value mixing two
// publications fails consistent().
struct Params {
  std::uint64_t version = 0;
  std::uint64_t k1 = 0;
  std::uint64_t k2 = 0;
  std::int64_t offset = 0;
  double gain = 0.0;
  double scale = 0.0;
  std::uint32_t flags = 0;
  std::uint32_t mode = 0;
  std::uint64_t check = 0;
};

Params make_params(std::uint64_t version) {
  Params p;
  p.version = version;
  p.k1 = version * 0x9E3779B97F4A7C15ULL;
  p.k2 = ~version ^ (version << 29);
  p.offset = -static_cast<std::int64_t>(version) * 3;
  p.gain = static_cast<double>(version) * 0.5;  // exact below 2^52
  p.scale = 1.0 + static_cast<double>(version % 1024);
  p.flags = static_cast<std::uint32_t>(version * 2654435761ULL);
  p.mode = static_cast<std::uint32_t>(version % 7);
  p.check = p.version ^ p.k1 ^ (p.k2 * 0xBF58476D1CE4E5B9ULL) ^
            static_cast<std::uint64_t>(p.offset) ^ (std::uint64_t{p.flags} << 32) ^ p.mode;
  return p;
}

bool consistent(const Params& p) {
  const Params e = make_params(p.version);
  return p.k1 == e.k1 && p.k2 == e.k2 && p.offset == e.offset && p.gain == e.gain &&
         p.scale == e.scale && p.flags == e.flags && p.mode == e.mode && p.check == e.check;
}

TEST(DoubleBufferTest, ApiIsNoexcept) {
  DoubleBuffer<Params> buffer;
  static_assert(noexcept(buffer.read_rt()));
  static_assert(noexcept(buffer.write(Params{})));
  SUCCEED();
}

TEST(DoubleBufferTest, ReadsInitialValueBeforeAnyWrite) {
  DoubleBuffer<Params> buffer(make_params(5));
  for (int k = 0; k < 3; ++k) {
    const Params p = buffer.read_rt();
    EXPECT_EQ(p.version, 5U);
    EXPECT_TRUE(consistent(p));
  }
  DoubleBuffer<Params> zeroed;
  EXPECT_EQ(zeroed.read_rt().version, 0U);
  EXPECT_EQ(zeroed.read_rt().check, 0U);
}

TEST(DoubleBufferTest, ReadsLatestWrite) {
  DoubleBuffer<Params> buffer;
  buffer.write(make_params(1));
  EXPECT_EQ(buffer.read_rt().version, 1U);
  buffer.write(make_params(2));
  buffer.write(make_params(3));
  const Params p = buffer.read_rt();
  EXPECT_EQ(p.version, 3U);
  EXPECT_TRUE(consistent(p));
}

TEST(DoubleBufferTest, AlternatesSlotsManyTimes) {
  DoubleBuffer<Params> buffer;
  for (std::uint64_t v = 1; v <= 10'001; ++v) {  // odd count: ends on the other slot
    buffer.write(make_params(v));
    const Params p = buffer.read_rt();
    ASSERT_EQ(p.version, v);
    ASSERT_TRUE(consistent(p));
  }
  // No read ever overlapped a publication, so the writer never had a reason to wait.
  EXPECT_EQ(buffer.writer_waits(), 0U);
}

TEST(DoubleBufferStressTest, ReaderNeverSeesTornOrOlderValue) {
  const std::uint64_t reads_wanted = stress_handoffs();
  const std::uint64_t min_versions = reads_wanted / 10 == 0 ? 1 : reads_wanted / 10;
  auto buffer = std::make_unique<DoubleBuffer<Params>>(make_params(0));
  std::atomic<bool> go{false};
  std::atomic<bool> reader_has_enough{false};
  std::atomic<bool> writer_done{false};

  // The writer keeps publishing for as long as the reader reads (and at least min_versions
  // times), so the two overlap for the whole test instead of one finishing before the other
  // has started.
  std::uint64_t final_version = 0;
  std::thread writer([&] {
    while (!go.load(std::memory_order_acquire)) {
      std::this_thread::yield();
    }
    std::uint64_t v = 0;
    while (v < min_versions || !reader_has_enough.load(std::memory_order_relaxed)) {
      buffer->write(make_params(++v));
    }
    final_version = v;
    writer_done.store(true, std::memory_order_release);
  });

  std::uint64_t reads = 0;
  std::uint64_t new_versions_seen = 0;
  std::uint64_t torn = 0;
  std::uint64_t backwards = 0;
  std::uint64_t last = 0;
  std::thread reader([&] {
    go.store(true, std::memory_order_release);
    for (;;) {
      // Sampled before the read: once the writer is done, the read after it must see the end.
      const bool done = writer_done.load(std::memory_order_acquire);
      const Params p = buffer->read_rt();
      ++reads;
      if (!consistent(p)) {
        ++torn;
      }
      if (p.version < last) {
        ++backwards;
      } else if (p.version > last) {
        ++new_versions_seen;
        last = p.version;
      }
      if (reads >= reads_wanted) {
        if (done) {
          break;
        }
        reader_has_enough.store(true, std::memory_order_relaxed);
      }
    }
  });

  writer.join();
  reader.join();

  EXPECT_EQ(torn, 0U);
  EXPECT_EQ(backwards, 0U);
  EXPECT_GE(reads, reads_wanted);
  EXPECT_GE(final_version, min_versions);
  EXPECT_EQ(last, final_version);  // the handoff made progress all the way to the last version
  RecordProperty("reads", std::to_string(reads));
  RecordProperty("versions", std::to_string(final_version));
  RecordProperty("new_versions_seen", std::to_string(new_versions_seen));
  RecordProperty("writer_waits", std::to_string(buffer->writer_waits()));
}

// The writer publishes the next version only after the reader has seen the previous one, so
// every version is handed off: a deterministic count of handoffs, independent of scheduling.
TEST(DoubleBufferStressTest, LockstepHandsOffEveryVersion) {
  // Each handoff is a round trip between the threads (slow under TSAN), hence the smaller count.
  const std::uint64_t versions = stress_handoffs() / 1000 == 0 ? 1 : stress_handoffs() / 1000;
  auto buffer = std::make_unique<DoubleBuffer<Params>>(make_params(0));
  std::atomic<std::uint64_t> acked{0};

  std::thread writer([&] {
    for (std::uint64_t v = 1; v <= versions; ++v) {
      buffer->write(make_params(v));
      while (acked.load(std::memory_order_acquire) < v) {
        std::this_thread::yield();
      }
    }
  });

  std::uint64_t handoffs = 0;
  std::uint64_t torn = 0;
  std::uint64_t skipped_or_backwards = 0;
  std::thread reader([&] {
    std::uint64_t last = 0;
    while (last < versions) {
      const Params p = buffer->read_rt();
      if (!consistent(p)) {
        ++torn;
      }
      if (p.version > last) {
        if (p.version != last + 1) {
          ++skipped_or_backwards;
        }
        ++handoffs;
        last = p.version;
        acked.store(last, std::memory_order_release);
      } else if (p.version < last) {
        ++skipped_or_backwards;  // not acknowledged, so a failure cannot stall the writer
      }
    }
  });

  writer.join();
  reader.join();

  EXPECT_EQ(torn, 0U);
  EXPECT_EQ(skipped_or_backwards, 0U);
  EXPECT_EQ(handoffs, versions);
  RecordProperty("handoffs", std::to_string(handoffs));
  RecordProperty("writer_waits", std::to_string(buffer->writer_waits()));
}

}  // namespace
}  // namespace linetrack::rt
