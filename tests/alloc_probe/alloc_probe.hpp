#pragma once
/// @file
/// The allocation probe: counts every heap allocator call made by the threads it watches.
///
/// Interposed (the probe defines them, forwarding to glibc's `__libc_*`): malloc, calloc,
/// realloc, free, posix_memalign, aligned_alloc, memalign, valloc, pvalloc, and every
/// replaceable operator new / new[] (plain, nothrow, aligned, aligned nothrow) and delete.
/// Calls that never reach these symbols are not seen: glibc's internal allocations that bypass
/// its own PLT (thread start/exit, dynamic loader) and memory got by mmap/brk/sbrk directly.
///
/// Which threads are watched: a thread is counted while its name is `lt-loop` (the name the
/// loop thread takes once its set-up is done and gives up when the executive returns; the
/// probe interposes pthread_setname_np to see it), or while it asked to be counted through
/// linetrack_alloc_probe_count_this_thread().
///
/// Two ways to use it: linked into a test executable (library `linetrack_alloc_probe`), or
/// preloaded into any process (`LD_PRELOAD=liblinetrack_alloc_probe_preload.so`); with the
/// environment variable LINETRACK_ALLOC_REPORT=FILE the counts are appended to FILE at exit as
/// one line `alloc-probe pid=P threads=N malloc=.. calloc=.. ... free=..`.
///
/// Under AddressSanitizer or ThreadSanitizer the C allocators belong to the sanitizer: only the
/// operator new/delete family is counted there (kind `new`, `delete`).

#include <cstdint>

extern "C" {

struct LinetrackAllocCounts {
  std::uint64_t malloc_calls;
  std::uint64_t calloc_calls;
  std::uint64_t realloc_calls;
  std::uint64_t memalign_calls;  ///< posix_memalign, aligned_alloc, memalign, valloc, pvalloc
  std::uint64_t new_calls;       ///< every operator new / new[] variant
  std::uint64_t free_calls;      ///< free and every operator delete / delete[] variant
  std::uint64_t threads;         ///< threads that were watched at some time
  bool c_allocators_counted;     ///< false under a sanitizer
};

/// Counts the calling thread's allocations from now on (@p on) or stops. Any thread.
void linetrack_alloc_probe_count_this_thread(bool on);
/// The counts so far (all watched threads).
LinetrackAllocCounts linetrack_alloc_probe_counts();
/// Sets every count to zero.
void linetrack_alloc_probe_reset();
}

/// Sum of every allocating call.
inline std::uint64_t allocations(const LinetrackAllocCounts& c) {
  return c.malloc_calls + c.calloc_calls + c.realloc_calls + c.memalign_calls + c.new_calls;
}
