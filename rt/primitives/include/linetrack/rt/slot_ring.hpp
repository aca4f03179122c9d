#pragma once
/// @file
/// Bounded single-producer/single-consumer ring of large fixed-size slots (a header plus a byte
/// buffer each, e.g. a camera frame) that both sides use in place: the RT loop fills a slot
/// without copying through a temporary, the consumer reads it where it is.
///
/// @par Guarantees
/// - Producer: try_claim_rt() returns the next free slot (or nullptr when all are in use, and
///   counts a drop); it may fill it over several calls; publish_rt() hands it to the consumer.
///   Claiming again before publishing returns the same slot (nothing is handed over twice).
/// - Consumer: try_front() returns the oldest published slot or nullptr; pop() gives it back.
/// - Both sides are noexcept and wait-free (bounded steps, no allocation, no syscall, no retry
///   loop); all storage is allocated by the constructor (setup time).
/// - FIFO: each published slot is seen by the consumer exactly once, in publish order, with
///   everything the producer wrote before publish_rt().
///
/// @par Memory ordering
/// As in SpscRing: tail_ is stored only by the producer (release in publish_rt), head_ only by
/// the consumer (release in pop). The consumer loads tail_ with acquire before reading a slot,
/// so the producer's writes happen-before its reads; the producer loads head_ with acquire
/// before claiming a slot, so the consumer's reads happen-before the producer's overwrite.
///
/// @par Undefined
/// Two producers or two consumers; use concurrent with construction or destruction.

#include <algorithm>
#include <atomic>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <type_traits>
#include <vector>

namespace linetrack::rt {

template <class Header>
class SlotRing {
  static_assert(std::is_trivially_copyable_v<Header>, "SlotRing headers are plain data");

 public:
  struct Slot {
    Header header{};
    std::span<std::uint8_t> bytes;  ///< bytes_per_slot bytes, owned by the ring
  };

  /// Setup time only (allocates). @p capacity: a power of two.
  SlotRing(std::size_t capacity, std::size_t bytes_per_slot)
      : storage_(capacity * bytes_per_slot), slots_(capacity), mask_(capacity - 1) {
    if (capacity == 0 || !std::has_single_bit(capacity)) {
      throw std::invalid_argument("SlotRing capacity must be a power of two");
    }
    for (std::size_t i = 0; i < capacity; ++i) {
      slots_[i].bytes =
          std::span<std::uint8_t>(storage_.data() + i * bytes_per_slot, bytes_per_slot);
    }
  }
  SlotRing(const SlotRing&) = delete;
  SlotRing& operator=(const SlotRing&) = delete;

  /// Producer only. The slot to fill, or nullptr (and a drop counted) when none is free.
  Slot* try_claim_rt() noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail - head_cache_ == slots_.size()) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail - head_cache_ == slots_.size()) {
        dropped_.store(dropped_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
        return nullptr;
      }
    }
    return &slots_[tail & mask_];
  }
  /// Producer only, after a successful try_claim_rt(): hands the slot to the consumer.
  void publish_rt() noexcept {
    tail_.store(tail_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
  }

  /// Consumer only. The oldest published slot, or nullptr.
  const Slot* try_front() noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head == tail_cache_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head == tail_cache_) {
        return nullptr;
      }
    }
    return &slots_[head & mask_];
  }
  /// Consumer only, after a successful try_front(): gives the slot back to the producer.
  void pop() noexcept {
    head_.store(head_.load(std::memory_order_relaxed) + 1, std::memory_order_release);
  }

  /// Any thread. Published slots not yet popped, at some moment during the call.
  [[nodiscard]] std::size_t size_approx() const noexcept {
    const std::size_t head = head_.load(std::memory_order_acquire);
    const std::size_t tail = tail_.load(std::memory_order_acquire);
    return std::min(tail - head, slots_.size());
  }
  /// Any thread. Claims refused because every slot was in use.
  [[nodiscard]] std::uint64_t dropped() const noexcept {
    return dropped_.load(std::memory_order_relaxed);
  }
  [[nodiscard]] std::size_t capacity() const noexcept { return slots_.size(); }

 private:
  static constexpr std::size_t kCacheLine = 64;
  std::vector<std::uint8_t> storage_;
  std::vector<Slot> slots_;
  std::size_t mask_;
  alignas(kCacheLine) std::atomic<std::size_t> tail_{0};
  alignas(kCacheLine) std::size_t head_cache_ = 0;
  std::atomic<std::uint64_t> dropped_{0};
  alignas(kCacheLine) std::atomic<std::size_t> head_{0};
  alignas(kCacheLine) std::size_t tail_cache_ = 0;
};

}  // namespace linetrack::rt
