// The allocation probe must see every allocator it claims to count, on a watched thread only,
// or a zero from it would prove nothing.
#include "alloc_probe.hpp"

#include <gtest/gtest.h>
#include <malloc.h>
#include <pthread.h>

#include <cstdlib>
#include <memory>
#include <new>
#include <thread>

namespace {

// Kept from the optimiser: an allocation whose result is unused may be elided.
void* volatile g_sink = nullptr;

TEST(AllocProbe, CountsEveryAllocatorOnAWatchedThreadOnly) {
  linetrack_alloc_probe_reset();
  std::thread([] {
    void* p = nullptr;
    g_sink = std::malloc(8);  // not watched yet
    std::free(g_sink);
    linetrack_alloc_probe_count_this_thread(true);
    g_sink = std::malloc(8);
    g_sink = std::realloc(g_sink, 64);
    std::free(g_sink);
    g_sink = std::calloc(4, 8);
    std::free(g_sink);
    ASSERT_EQ(posix_memalign(&p, 64, 128), 0);
    std::free(p);
    g_sink = std::aligned_alloc(64, 128);
    std::free(g_sink);
    g_sink = memalign(64, 128);
    std::free(g_sink);
    g_sink = ::operator new(16);
    ::operator delete(g_sink);
    g_sink = ::operator new(16, std::nothrow);
    ::operator delete(g_sink, std::nothrow);
    g_sink = ::operator new (16, std::align_val_t{64});
    ::operator delete (g_sink, std::align_val_t{64});
    g_sink = ::operator new[](16);
    ::operator delete[](g_sink);
    linetrack_alloc_probe_count_this_thread(false);
    g_sink = std::malloc(8);  // no longer watched
    std::free(g_sink);
  }).join();
  const LinetrackAllocCounts c = linetrack_alloc_probe_counts();
  EXPECT_EQ(c.new_calls, 4U);
  if (c.c_allocators_counted) {
    EXPECT_EQ(c.malloc_calls, 1U);
    EXPECT_EQ(c.realloc_calls, 1U);
    EXPECT_EQ(c.calloc_calls, 1U);
    EXPECT_EQ(c.memalign_calls, 3U);
    EXPECT_EQ(c.free_calls, 9U);  // 5 free + 4 delete
  } else {
    EXPECT_EQ(c.free_calls, 4U);  // a sanitizer owns the C allocators: delete only
  }
}

TEST(AllocProbe, TheNameLtLoopOpensTheWindowAndAnotherNameClosesIt) {
  linetrack_alloc_probe_reset();
  std::thread([] {
    (void)pthread_setname_np(pthread_self(), "lt-loop");
    g_sink = ::operator new(16);
    ::operator delete(g_sink);
    (void)pthread_setname_np(pthread_self(), "lt-loop-done");
    g_sink = ::operator new(16);
    ::operator delete(g_sink);
  }).join();
  EXPECT_EQ(linetrack_alloc_probe_counts().new_calls, 1U);
}

}  // namespace
