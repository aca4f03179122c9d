#pragma once
/// @file
/// Hands the newest of a stream of large values (camera frames) from one producer thread to one
/// consumer (the RT loop) without either side ever waiting: three slots, the producer fills its
/// back slot and publishes it, the consumer takes the newest published slot as its front and
/// keeps reading it as long as it likes. Values the consumer did not take in time are
/// overwritten (the newest wins) and counted by the caller if it cares.
///
/// @par Protocol
/// One atomic byte: bits 0-1 the index of the middle (last published) slot, bit 2 (kFresh) set
/// when the middle slot holds a value the consumer has not taken. The producer owns back_, the
/// consumer owns front_; the three indices are always a permutation of {0, 1, 2}.
/// - Producer, publish(): `old = state_.exchange(back_ | kFresh, acq_rel)`; `back_ = old & 3`.
/// - Consumer, try_take_rt(): if `state_.load(relaxed)` has kFresh,
///   `old = state_.exchange(front_, acq_rel)`; `front_ = old & 3`; true.
/// The exchange (release) makes the producer's writes to the slot visible to the consumer's
/// exchange (acquire) that takes it; a slot is written only while it is the producer's back,
/// read only while it is the consumer's front.
///
/// @par Sides
/// back()/publish() only from the producer thread; try_take_rt()/front() only from the consumer.
/// Both wait-free: one atomic exchange each.

#include <array>
#include <atomic>
#include <cstdint>

namespace linetrack::rt {

template <class T>
class TripleBuffer {
 public:
  TripleBuffer() = default;
  TripleBuffer(const TripleBuffer&) = delete;
  TripleBuffer& operator=(const TripleBuffer&) = delete;

  /// Producer: the slot to fill next (stable until publish()).
  T& back() noexcept { return slots_[back_]; }
  /// Producer: makes back() the newest value; returns true if it replaced one the consumer had
  /// not taken (an overwritten value).
  bool publish() noexcept {
    const std::uint8_t old =
        state_.exchange(static_cast<std::uint8_t>(back_ | kFresh), std::memory_order_acq_rel);
    back_ = old & kIndex;
    return (old & kFresh) != 0;
  }
  /// Consumer: makes the newest published value front(); false when none is new. RT-safe.
  bool try_take_rt() noexcept {
    if ((state_.load(std::memory_order_relaxed) & kFresh) == 0) {
      return false;
    }
    const std::uint8_t old = state_.exchange(front_, std::memory_order_acq_rel);
    front_ = old & kIndex;
    return true;
  }
  /// Consumer: the value taken last (default-constructed before the first take). RT-safe.
  const T& front() const noexcept { return slots_[front_]; }
  /// Setup only (no thread running): every slot, e.g. to preallocate.
  std::array<T, 3>& slots() noexcept { return slots_; }

 private:
  static constexpr std::uint8_t kIndex = 3;
  static constexpr std::uint8_t kFresh = 4;
  std::array<T, 3> slots_{};
  alignas(64) std::atomic<std::uint8_t> state_{1};  // middle slot 1, nothing fresh
  alignas(64) std::uint8_t back_ = 0;               // producer's
  alignas(64) std::uint8_t front_ = 2;              // consumer's
};

}  // namespace linetrack::rt
