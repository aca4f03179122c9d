#pragma once
/// @file
/// Bounded single-producer/single-consumer queue, after rigtorp's SPSCQueue: the RT loop hands
/// values (records, telemetry) to a normal thread without locks.
///
/// @par Guarantees
/// - One producer thread calls try_push_rt(), one consumer thread calls try_pop(); the two run
///   concurrently. size_approx(), dropped() and capacity() may be called from any thread.
/// - try_push_rt() and try_pop() are noexcept and wait-free: a bounded number of steps, no
///   allocation, no syscall, no retry loop. try_push_rt() is RT-safe provided T's copy
///   assignment is (it is for a trivially copyable T, the intended use).
/// - FIFO: every value accepted by try_push_rt() is popped exactly once, in push order. A push
///   onto a full ring is rejected (returns false), leaves the ring unchanged and increments
///   dropped().
/// - All @p Capacity slots are usable: the indices run freely and are masked, so no slot is kept
///   empty to tell full from empty. They are 64-bit and wrap correctly because @p Capacity, a
///   power of two, divides 2^64.
/// - Storage is a std::array inside the object: create it at setup time (as a member or with
///   std::make_unique), as it is usually too large for a stack.
///
/// @par Undefined
/// - Two threads calling try_push_rt() concurrently, or two calling try_pop() concurrently:
///   the owner's index and the slot are plain read-modify-write without synchronisation. A role
///   may move to another thread only through a handover that itself synchronises (join, mutex).
/// - Any use concurrent with construction or destruction.
///
/// @par Memory ordering
/// tail_ (next slot to write) is stored only by the producer, head_ (next slot to read) only by
/// the consumer, so each side loads its own index relaxed.
/// - Publication: the producer writes slots_[tail] and then stores tail + 1 with release; the
///   consumer loads tail_ with acquire before it reads the slot. Seeing the new tail therefore
///   makes the slot write happen-before the slot read: no torn or stale value.
/// - Reuse: the consumer copies slots_[head] out and then stores head + 1 with release; the
///   producer loads head_ with acquire before it overwrites a slot. Seeing the new head makes the
///   consumer's read happen-before the overwrite.
/// - Cached indices: head_cache_ (producer only) and tail_cache_ (consumer only) hold the last
///   value each side loaded of the other's index. Indices only grow, so a stale head makes the
///   ring look fuller and a stale tail makes it look emptier than it is; neither can make a side
///   touch a slot it does not own. A side reloads the other's index only when its cached view
///   says full (producer) or empty (consumer), so in the steady state the other side's cache
///   line is pulled once per batch rather than on every call.
/// - dropped_ has one writer and guards no other data, so relaxed loads and stores suffice; a
///   reader on another thread gets a value that was exact at some recent moment.

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <type_traits>

namespace linetrack::rt {

/// Bounded wait-free SPSC queue of @p Capacity values of @p T; see the file comment for the
/// full contract.
template <class T, std::size_t Capacity>
class SpscRing {
  static_assert(Capacity > 0 && std::has_single_bit(Capacity),
                "SpscRing capacity must be a power of two");
  static_assert(std::is_nothrow_copy_assignable_v<T>,
                "SpscRing elements are copied on the RT path, which cannot throw");
  static_assert(std::is_nothrow_default_constructible_v<T>,
                "SpscRing preallocates its storage by default-constructing every slot");
  static_assert(std::atomic<std::size_t>::is_always_lock_free &&
                    std::atomic<std::uint64_t>::is_always_lock_free,
                "SpscRing needs lock-free atomics to be usable from the RT loop");

 public:
  SpscRing() noexcept = default;
  SpscRing(const SpscRing&) = delete;
  SpscRing& operator=(const SpscRing&) = delete;
  SpscRing(SpscRing&&) = delete;
  SpscRing& operator=(SpscRing&&) = delete;
  ~SpscRing() = default;

  /// Producer only. Appends a copy of @p value; returns false and increments dropped() when the
  /// ring is full. Wait-free and RT-safe if T's copy assignment is.
  bool try_push_rt(const T& value) noexcept {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail - head_cache_ == Capacity) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail - head_cache_ == Capacity) {
        // Single writer: a plain increment avoids a locked instruction on the RT path.
        dropped_.store(dropped_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
        return false;
      }
    }
    slots_[tail & kMask] = value;
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  /// Consumer only. Moves the oldest value into @p out and returns true, or returns false and
  /// leaves @p out untouched when the ring is empty. Wait-free; not meant for the RT loop only
  /// because the consumer is a normal thread.
  bool try_pop(T& out) noexcept {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head == tail_cache_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head == tail_cache_) {
        return false;
      }
    }
    out = slots_[head & kMask];
    head_.store(head + 1, std::memory_order_release);
    return true;
  }

  /// Any thread. Number of values in the ring at some moment during the call, in
  /// [0, capacity()]; exact only when neither side is running.
  std::size_t size_approx() const noexcept {
    // head first: it never passes tail, so a later tail is at least as large and the difference
    // cannot underflow; it can overshoot Capacity if both sides moved in between.
    const std::size_t head = head_.load(std::memory_order_acquire);
    const std::size_t tail = tail_.load(std::memory_order_acquire);
    return std::min(tail - head, Capacity);
  }

  /// Any thread. Number of pushes rejected because the ring was full, since construction.
  std::uint64_t dropped() const noexcept { return dropped_.load(std::memory_order_relaxed); }

  /// Number of values the ring holds when full.
  static constexpr std::size_t capacity() noexcept { return Capacity; }

 private:
  // 64 rather than std::hardware_destructive_interference_size: GCC warns (-Winterference-size,
  // an error here) that the latter may change with -mtune, which would change this layout.
  static constexpr std::size_t kCacheLine = 64;
  static constexpr std::size_t kMask = Capacity - 1;

  // Each index and each cache on its own line, so a side's stores to its own line do not evict
  // the line the other side is reading.
  alignas(kCacheLine) std::atomic<std::size_t> tail_{0};
  alignas(kCacheLine) std::size_t head_cache_ = 0;
  std::atomic<std::uint64_t> dropped_{0};
  alignas(kCacheLine) std::atomic<std::size_t> head_{0};
  alignas(kCacheLine) std::size_t tail_cache_ = 0;
  alignas(kCacheLine) alignas(T) std::array<T, Capacity> slots_{};
};

}  // namespace linetrack::rt
