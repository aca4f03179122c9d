#pragma once
/// @file
/// Hands a parameter set (a plain, trivially copyable struct) from one writer thread (the
/// adaptation thread, low priority) to one reader (the RT loop). The reader is wait-free and
/// never sees a torn value; the writer may wait for the reader, but never holds anything the
/// reader needs while it does.
///
/// @par Protocol
/// Two slots and one 32-bit state word: bit 0 (kPublished) is the index of the published slot,
/// bit 1 (kReading) is set while the reader copies a slot. The writer alone changes bit 0, the
/// reader alone changes bit 1.
/// - Reader, read_rt(): `s = state_.fetch_add(kReading, acq_rel)`; copy `slots_[s & 1]`;
///   `state_.fetch_and(~kReading, release)`. Adding kReading sets bit 1 exactly like an OR
///   would, because only the reader sets it and it is clear between reads; but fetch_or whose
///   result is used compiles to a compare-exchange retry loop on x86, while fetch_add is a
///   single `lock xadd`.
/// - Writer, write(): the writer keeps the published index (published_) itself, since nobody
///   else changes bit 0. If the previous publication found the reader active (must_wait_), it
///   spins with std::this_thread::yield() until one `state_.load(acquire)` shows kReading clear;
///   then it copies the value into `slots_[1 - published_]` and publishes it with
///   `old = state_.fetch_xor(kPublished, acq_rel)`, remembering `must_wait_ = old & kReading`.
///
/// @par Which slot each side touches
/// The reader copies the slot named by the state it read in its fetch_add, i.e. the slot
/// published at that point of the state word's modification order. The writer writes only the
/// unpublished slot. So the one read that can be on the slot the writer is about to write is a
/// read whose fetch_add came before the writer's last flip and whose fetch_and has not come yet,
/// i.e. a read in progress at that flip (before the first flip no read has used slot 1); a read
/// starting after the flip uses the new slot, which the writer leaves alone until its next flip.
///
/// @par Why no read is torn
/// - Reader against the slot being written: if the last flip saw kReading clear, the read before
///   it had ended; its fetch_and (release) is read by the flip (acq_rel), so the read
///   happens-before the next write of its slot. If the flip saw kReading set, that read is still
///   on the slot now being reused; the writer waits for a load (acquire, coherence-ordered after
///   its own flip) showing kReading clear. kReading stays set until that read's fetch_and, so the
///   load reads that fetch_and or a later RMW in its release sequence: again the read
///   happens-before the overwrite.
/// - Writer's data against the reader: the copy into a slot is sequenced before the flip
///   (release), and a read that uses the slot read the flip or a later RMW in its release
///   sequence with acquire, so the whole copy is visible.
///
/// @par Why the reader is wait-free
/// read_rt() is two atomic RMWs that always succeed (`lock xadd` and `lock and` on x86, single
/// LSE instructions on AArch64 from ARMv8.1) around a copy of sizeof(T) bytes: no loop, no
/// branch on what the writer did, no syscall. The writer never makes the reader wait; it waits
/// for the reader. (A target without such instructions, e.g. ARMv8.0 with LL/SC, turns each RMW
/// into a retry loop: still lock-free, no longer strictly wait-free.)
///
/// @par Liveness of the writer
/// write() waits at most one read, but it must see a moment between two reads. A reader calling
/// read_rt() back to back with no work in between can therefore starve the writer (a delay,
/// never a torn value); the RT loop reads once per period, so this does not arise there.
///
/// @par Undefined
/// - Two threads calling write() concurrently (both write the same unpublished slot, and each
///   tracks published_ on its own), or two calling read_rt() concurrently (the second fetch_and
///   clears kReading while the first still copies). A role may move to another thread only
///   through a handover that itself synchronises (join, mutex).
/// - Any use concurrent with construction or destruction.
///
/// Versioning is left to T: put a counter in it if the reader needs to detect new values.

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <thread>
#include <type_traits>

namespace linetrack::rt {

/// One writer, one wait-free reader, exactly two slots; see the file comment for the protocol.
template <class T>
class DoubleBuffer {
  static_assert(std::is_trivially_copyable_v<T>,
                "DoubleBuffer copies T on the RT path: it must be trivially copyable");
  static_assert(std::atomic<std::uint32_t>::is_always_lock_free &&
                    std::atomic<std::uint64_t>::is_always_lock_free,
                "DoubleBuffer needs lock-free atomics to be usable from the RT loop");

 public:
  /// Both slots start as @p initial, so read_rt() is valid before the first write().
  explicit DoubleBuffer(const T& initial = T{}) noexcept : slots_{Slot{initial}, Slot{initial}} {}
  DoubleBuffer(const DoubleBuffer&) = delete;
  DoubleBuffer& operator=(const DoubleBuffer&) = delete;
  DoubleBuffer(DoubleBuffer&&) = delete;
  DoubleBuffer& operator=(DoubleBuffer&&) = delete;
  ~DoubleBuffer() = default;

  /// Reader only (one thread). Returns the most recently published value, never a torn one.
  /// Wait-free and RT-safe. Not const because two concurrent calls are undefined.
  T read_rt() noexcept {
    const std::uint32_t s = state_.fetch_add(kReading, std::memory_order_acq_rel);
    const T out = slots_[s & kPublished].value;
    state_.fetch_and(~kReading, std::memory_order_release);
    return out;
  }

  /// Writer only (one thread). Publishes a copy of @p value for the following read_rt() calls.
  /// May yield while a read that began before the previous publication is still copying; holds
  /// nothing the reader needs meanwhile. Not RT-safe (it may spin and yield).
  void write(const T& value) noexcept {
    if (must_wait_ && (state_.load(std::memory_order_acquire) & kReading) != 0) {
      waits_.store(waits_.load(std::memory_order_relaxed) + 1, std::memory_order_relaxed);
      do {
        std::this_thread::yield();
      } while ((state_.load(std::memory_order_acquire) & kReading) != 0);
    }
    const std::uint32_t target = published_ ^ kPublished;
    slots_[target].value = value;
    const std::uint32_t old = state_.fetch_xor(kPublished, std::memory_order_acq_rel);
    published_ = target;
    must_wait_ = (old & kReading) != 0;
  }

  /// Any thread. Number of write() calls that had to wait for the reader, since construction.
  std::uint64_t writer_waits() const noexcept { return waits_.load(std::memory_order_relaxed); }

 private:
  static constexpr std::uint32_t kPublished = 1U;
  static constexpr std::uint32_t kReading = 2U;
  // 64 rather than std::hardware_destructive_interference_size: GCC warns (-Winterference-size,
  // an error here) that the latter may change with -mtune, which would change this layout.
  static constexpr std::size_t kCacheLine = 64;

  // Own lines, so the writer filling one slot does not evict the slot the reader is copying.
  struct alignas(kCacheLine) alignas(T) Slot {
    T value;
  };

  std::array<Slot, 2> slots_;
  alignas(kCacheLine) std::atomic<std::uint32_t> state_{0};
  // Writer only; off state_'s line, which the reader's RMWs keep taking away from the writer.
  alignas(kCacheLine) std::uint32_t published_ = 0;
  bool must_wait_ = false;
  std::atomic<std::uint64_t> waits_{0};
};

}  // namespace linetrack::rt
