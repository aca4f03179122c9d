// SpscRing: single-threaded contract tests, and a two-thread stress test meant for
// ThreadSanitizer. The stress size is LINETRACK_STRESS_HANDOFFS (default 10^7).
#include "linetrack/rt/spsc_ring.hpp"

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

// Every field derives from seq, so a value assembled from two different pushes fails check().
struct Item {
  std::uint64_t seq = 0;
  std::uint64_t a = 0;
  std::uint64_t b = 0;
  std::uint64_t check = 0;
};

constexpr std::uint64_t kMulA = 0x9E3779B97F4A7C15ULL;
constexpr std::uint64_t kMulB = 0xBF58476D1CE4E5B9ULL;

Item make_item(std::uint64_t seq) {
  Item item;
  item.seq = seq;
  item.a = seq * kMulA;
  item.b = ~seq ^ (seq << 17);
  item.check = seq ^ item.a ^ (item.b * kMulB);
  return item;
}

bool consistent(const Item& item) {
  const Item expected = make_item(item.seq);
  return item.a == expected.a && item.b == expected.b && item.check == expected.check;
}

static_assert(SpscRing<int, 16>::capacity() == 16);
static_assert(SpscRing<int, 1>::capacity() == 1);

TEST(SpscRingTest, ApiIsNoexcept) {
  SpscRing<Item, 4> ring;
  Item item;
  static_assert(noexcept(ring.try_push_rt(item)));
  static_assert(noexcept(ring.try_pop(item)));
  static_assert(noexcept(ring.size_approx()));
  static_assert(noexcept(ring.dropped()));
  SUCCEED();
}

TEST(SpscRingTest, EmptyPopFails) {
  SpscRing<int, 8> ring;
  int out = 42;
  EXPECT_FALSE(ring.try_pop(out));
  EXPECT_EQ(out, 42);  // untouched on failure
  EXPECT_EQ(ring.size_approx(), 0U);

  ASSERT_TRUE(ring.try_push_rt(7));
  ASSERT_TRUE(ring.try_pop(out));
  EXPECT_EQ(out, 7);
  EXPECT_FALSE(ring.try_pop(out));
  EXPECT_EQ(out, 7);
  EXPECT_EQ(ring.dropped(), 0U);
}

TEST(SpscRingTest, FifoOrder) {
  SpscRing<int, 8> ring;
  for (int k = 0; k < 8; ++k) {
    ASSERT_TRUE(ring.try_push_rt(100 + k));
    EXPECT_EQ(ring.size_approx(), static_cast<std::size_t>(k + 1));
  }
  for (int k = 0; k < 8; ++k) {
    int out = -1;
    ASSERT_TRUE(ring.try_pop(out));
    EXPECT_EQ(out, 100 + k);
  }
  int out = -1;
  EXPECT_FALSE(ring.try_pop(out));
}

TEST(SpscRingTest, FullRingRejectsAndCountsDrops) {
  SpscRing<int, 4> ring;
  for (int k = 0; k < 4; ++k) {
    ASSERT_TRUE(ring.try_push_rt(k));
  }
  EXPECT_EQ(ring.size_approx(), 4U);
  EXPECT_FALSE(ring.try_push_rt(10));
  EXPECT_FALSE(ring.try_push_rt(11));
  EXPECT_FALSE(ring.try_push_rt(12));
  EXPECT_EQ(ring.dropped(), 3U);
  EXPECT_EQ(ring.size_approx(), 4U);

  int out = -1;
  ASSERT_TRUE(ring.try_pop(out));
  EXPECT_EQ(out, 0);
  ASSERT_TRUE(ring.try_push_rt(4));  // the freed slot is usable again
  EXPECT_FALSE(ring.try_push_rt(13));
  EXPECT_EQ(ring.dropped(), 4U);

  // Rejected values were never stored.
  for (int k = 1; k <= 4; ++k) {
    ASSERT_TRUE(ring.try_pop(out));
    EXPECT_EQ(out, k);
  }
  EXPECT_FALSE(ring.try_pop(out));
  EXPECT_EQ(ring.dropped(), 4U);
}

TEST(SpscRingTest, CapacityOneHoldsOneValue) {
  SpscRing<int, 1> ring;
  ASSERT_TRUE(ring.try_push_rt(1));
  EXPECT_FALSE(ring.try_push_rt(2));
  int out = 0;
  ASSERT_TRUE(ring.try_pop(out));
  EXPECT_EQ(out, 1);
  ASSERT_TRUE(ring.try_push_rt(3));
  ASSERT_TRUE(ring.try_pop(out));
  EXPECT_EQ(out, 3);
  EXPECT_EQ(ring.dropped(), 1U);
}

TEST(SpscRingTest, WrapsAroundManyTimes) {
  SpscRing<Item, 4> ring;
  std::uint64_t next_push = 0;
  std::uint64_t next_pop = 0;
  // Batch sizes 1..4 and a consumer that lags by a varying amount move the fill level through
  // every value while the indices pass the capacity tens of thousands of times.
  for (int round = 0; round < 100'000; ++round) {
    const int batch = 1 + round % 4;
    for (int k = 0; k < batch; ++k) {
      if (ring.try_push_rt(make_item(next_push))) {
        ++next_push;
      }
    }
    const int pops = 1 + (round * 7) % 4;
    for (int k = 0; k < pops; ++k) {
      Item out;
      if (!ring.try_pop(out)) {
        break;
      }
      ASSERT_EQ(out.seq, next_pop);
      ASSERT_TRUE(consistent(out));
      ++next_pop;
    }
    ASSERT_EQ(ring.size_approx(), next_push - next_pop);
  }
  Item out;
  while (ring.try_pop(out)) {
    ASSERT_EQ(out.seq, next_pop);
    ++next_pop;
  }
  EXPECT_EQ(next_pop, next_push);
  EXPECT_GT(next_push, 100'000U);  // well over 4 * 10^4 wraps of a 4-slot ring
}

TEST(SpscRingStressTest, TwoThreadsHandOffInOrderWithoutLoss) {
  const std::uint64_t n = stress_handoffs();
  // Small enough that both full and empty are hit often, exercising the cache refresh paths.
  auto ring = std::make_unique<SpscRing<Item, 64>>();

  std::uint64_t rejected_pushes = 0;  // producer's own count, compared with dropped()
  std::thread producer([&] {
    for (std::uint64_t seq = 0; seq < n; ++seq) {
      const Item item = make_item(seq);
      while (!ring->try_push_rt(item)) {
        ++rejected_pushes;
        std::this_thread::yield();
      }
    }
  });

  std::uint64_t received = 0;
  std::uint64_t out_of_order = 0;
  std::uint64_t bad_checksum = 0;
  std::uint64_t first_bad_seq = 0;
  std::thread consumer([&] {
    std::uint64_t expected = 0;
    while (received < n) {
      Item item;
      if (!ring->try_pop(item)) {
        std::this_thread::yield();
        continue;
      }
      if (item.seq != expected && out_of_order++ == 0) {
        first_bad_seq = item.seq;
      }
      if (!consistent(item) && bad_checksum++ == 0 && out_of_order == 0) {
        first_bad_seq = item.seq;
      }
      expected = item.seq + 1;
      ++received;
    }
  });

  producer.join();
  consumer.join();

  EXPECT_EQ(received, n);
  EXPECT_EQ(out_of_order, 0U) << "first out-of-order seq " << first_bad_seq;
  EXPECT_EQ(bad_checksum, 0U) << "first torn seq " << first_bad_seq;
  EXPECT_EQ(ring->dropped(), rejected_pushes);
  Item extra;
  EXPECT_FALSE(ring->try_pop(extra));
  RecordProperty("handoffs", std::to_string(n));
  RecordProperty("rejected_pushes", std::to_string(rejected_pushes));
}

}  // namespace
}  // namespace linetrack::rt
