// SlotRing: in-place SPSC hand-off of large slots (the recorder's frames).
#include "linetrack/rt/slot_ring.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <memory>
#include <string>
#include <thread>

namespace linetrack::rt {
namespace {

struct Header {
  std::uint64_t seq = 0;
  std::uint64_t sum = 0;
};

std::uint64_t handoffs() {
  const char* env = std::getenv("LINETRACK_STRESS_HANDOFFS");
  return env != nullptr ? std::strtoull(env, nullptr, 10) : 200'000;
}

void fill(SlotRing<Header>::Slot& s, std::uint64_t seq) {
  std::uint64_t sum = 0;
  for (std::size_t i = 0; i < s.bytes.size(); ++i) {
    s.bytes[i] = static_cast<std::uint8_t>((seq * 131 + i * 7) & 0xFF);
    sum += s.bytes[i];
  }
  s.header.seq = seq;
  s.header.sum = sum;
}

bool consistent(const SlotRing<Header>::Slot& s) {
  std::uint64_t sum = 0;
  for (std::size_t i = 0; i < s.bytes.size(); ++i) {
    if (s.bytes[i] != static_cast<std::uint8_t>((s.header.seq * 131 + i * 7) & 0xFF)) {
      return false;
    }
    sum += s.bytes[i];
  }
  return sum == s.header.sum;
}

TEST(SlotRing, FullEmptyAndClaimIsIdempotentUntilPublished) {
  SlotRing<Header> ring(4, 16);
  EXPECT_EQ(ring.try_front(), nullptr);
  auto* a = ring.try_claim_rt();
  ASSERT_NE(a, nullptr);
  EXPECT_EQ(ring.try_claim_rt(), a);  // not published yet: the same slot
  EXPECT_EQ(ring.try_front(), nullptr);
  for (std::uint64_t i = 0; i < 4; ++i) {
    auto* s = ring.try_claim_rt();
    ASSERT_NE(s, nullptr);
    fill(*s, i);
    ring.publish_rt();
  }
  EXPECT_EQ(ring.try_claim_rt(), nullptr);
  EXPECT_EQ(ring.dropped(), 1U);
  for (std::uint64_t i = 0; i < 4; ++i) {
    const auto* s = ring.try_front();
    ASSERT_NE(s, nullptr);
    EXPECT_EQ(s->header.seq, i);
    EXPECT_TRUE(consistent(*s));
    ring.pop();
  }
  EXPECT_EQ(ring.try_front(), nullptr);
  EXPECT_THROW(SlotRing<Header>(3, 8), std::invalid_argument);
}

TEST(SlotRingStressTest, TwoThreadsHandOffInPlaceWithoutTearing) {
  const std::uint64_t n = handoffs();
  auto ring = std::make_unique<SlotRing<Header>>(8, 48);
  std::uint64_t refused = 0;
  std::thread producer([&] {
    for (std::uint64_t seq = 0; seq < n; ++seq) {
      SlotRing<Header>::Slot* s = nullptr;
      while ((s = ring->try_claim_rt()) == nullptr) {
        ++refused;
        std::this_thread::yield();
      }
      fill(*s, seq);
      ring->publish_rt();
    }
  });
  std::uint64_t received = 0;
  std::uint64_t bad = 0;
  std::uint64_t out_of_order = 0;
  std::thread consumer([&] {
    while (received < n) {
      const auto* s = ring->try_front();
      if (s == nullptr) {
        std::this_thread::yield();
        continue;
      }
      out_of_order += s->header.seq != received ? 1 : 0;
      bad += consistent(*s) ? 0 : 1;
      ring->pop();
      ++received;
    }
  });
  producer.join();
  consumer.join();
  EXPECT_EQ(received, n);
  EXPECT_EQ(bad, 0U);
  EXPECT_EQ(out_of_order, 0U);
  EXPECT_EQ(ring->dropped(), refused);
  EXPECT_EQ(ring->try_front(), nullptr);
  RecordProperty("handoffs", std::to_string(n));
}

}  // namespace
}  // namespace linetrack::rt
