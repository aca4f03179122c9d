// TripleBuffer: newest-wins hand-off of large values. The stress test runs producer and consumer
// on two threads (under TSan in scripts/test.sh): every taken value must be whole (all words of
// a slot from the same publication) and the sequence of taken values strictly increasing.
#include "linetrack/rt/triple_buffer.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <cstdlib>
#include <thread>

namespace linetrack::rt {
namespace {

struct Frame {
  std::array<std::uint64_t, 64> words{};
};

TEST(TripleBuffer, TakesTheNewestAndOnlyOnce) {
  TripleBuffer<int> b;
  EXPECT_FALSE(b.try_take_rt());
  b.back() = 1;
  EXPECT_FALSE(b.publish());
  b.back() = 2;
  EXPECT_TRUE(b.publish());  // 1 was never taken: overwritten
  ASSERT_TRUE(b.try_take_rt());
  EXPECT_EQ(b.front(), 2);
  EXPECT_FALSE(b.try_take_rt());
  EXPECT_EQ(b.front(), 2);  // still readable
  b.back() = 3;
  EXPECT_FALSE(b.publish());
  ASSERT_TRUE(b.try_take_rt());
  EXPECT_EQ(b.front(), 3);
}

TEST(TripleBuffer, StressNoTornOrOutOfOrderValue) {
  const char* env = std::getenv("LINETRACK_STRESS_HANDOFFS");
  const std::uint64_t n = env != nullptr ? std::strtoull(env, nullptr, 10) : 200000;
  TripleBuffer<Frame> b;
  std::thread producer([&] {
    for (std::uint64_t v = 1; v <= n; ++v) {
      b.back().words.fill(v);
      (void)b.publish();
    }
  });
  std::uint64_t last = 0;
  std::uint64_t taken = 0;
  bool torn = false;
  bool order = true;
  while (last < n) {
    if (b.try_take_rt()) {
      const Frame& f = b.front();
      const std::uint64_t v = f.words[0];
      for (const std::uint64_t w : f.words) {
        torn = torn || w != v;
      }
      order = order && v > last;
      last = v;
      ++taken;
    }
  }
  producer.join();
  EXPECT_FALSE(torn);
  EXPECT_TRUE(order);
  EXPECT_GT(taken, 0U);
  std::printf("%llu publications, %llu taken\n", static_cast<unsigned long long>(n),
              static_cast<unsigned long long>(taken));
}

}  // namespace
}  // namespace linetrack::rt
