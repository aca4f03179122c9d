// The allocation probe (see alloc_probe.hpp): interposes the C allocators and the replaceable
// operator new/delete family, counts the calls of watched threads, forwards to glibc.
#include "alloc_probe.hpp"

#include <dlfcn.h>
#include <pthread.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define LINETRACK_PROBE_C_ALLOCATORS 0
#else
#define LINETRACK_PROBE_C_ALLOCATORS 1
#endif

extern "C" {
void* __libc_malloc(std::size_t n);                       // NOLINT(readability-identifier-naming)
void* __libc_calloc(std::size_t n, std::size_t size);     // NOLINT(readability-identifier-naming)
void* __libc_realloc(void* p, std::size_t n);             // NOLINT(readability-identifier-naming)
void __libc_free(void* p);                                // NOLINT(readability-identifier-naming)
void* __libc_memalign(std::size_t align, std::size_t n);  // NOLINT(readability-identifier-naming)
void* __libc_valloc(std::size_t n);                       // NOLINT(readability-identifier-naming)
void* __libc_pvalloc(std::size_t n);                      // NOLINT(readability-identifier-naming)
}

namespace {

std::atomic<std::uint64_t> g_malloc{0};
std::atomic<std::uint64_t> g_calloc{0};
std::atomic<std::uint64_t> g_realloc{0};
std::atomic<std::uint64_t> g_memalign{0};
std::atomic<std::uint64_t> g_new{0};
std::atomic<std::uint64_t> g_free{0};
std::atomic<std::uint64_t> g_threads{0};

// Initial-exec TLS: reading it never allocates (a preloaded library's general-dynamic TLS may).
__attribute__((tls_model("initial-exec"))) thread_local bool t_named = false;
__attribute__((tls_model("initial-exec"))) thread_local bool t_asked = false;
__attribute__((tls_model("initial-exec"))) thread_local bool t_ever = false;

inline bool watched() noexcept { return t_named || t_asked; }

inline void note(std::atomic<std::uint64_t>& counter) noexcept {
  if (watched()) {
    counter.fetch_add(1, std::memory_order_relaxed);
  }
}

void mark_watched() noexcept {
  if (!t_ever) {
    t_ever = true;
    g_threads.fetch_add(1, std::memory_order_relaxed);
  }
}

#if LINETRACK_PROBE_C_ALLOCATORS
void* raw_malloc(std::size_t n) noexcept { return __libc_malloc(n); }
void* raw_memalign(std::size_t align, std::size_t n) noexcept { return __libc_memalign(align, n); }
void raw_free(void* p) noexcept { __libc_free(p); }
#else
void* raw_malloc(std::size_t n) noexcept { return std::malloc(n); }
void* raw_memalign(std::size_t align, std::size_t n) noexcept {
  void* p = nullptr;
  return posix_memalign(&p, align < sizeof(void*) ? sizeof(void*) : align, n) == 0 ? p : nullptr;
}
void raw_free(void* p) noexcept { std::free(p); }
#endif

void* new_or_throw(std::size_t n, std::size_t align) {
  note(g_new);
  n = n == 0 ? 1 : n;
  while (true) {
    void* p = align == 0 ? raw_malloc(n) : raw_memalign(align, n);
    if (p != nullptr) {
      return p;
    }
    std::new_handler h = std::get_new_handler();
    if (h == nullptr) {
      throw std::bad_alloc();
    }
    h();
  }
}

void* new_or_null(std::size_t n, std::size_t align) noexcept {
  try {
    return new_or_throw(n, align);
  } catch (...) {
    return nullptr;
  }
}

void delete_counted(void* p) noexcept {
  if (p != nullptr) {
    note(g_free);
    raw_free(p);
  }
}

// The report at exit, when LINETRACK_ALLOC_REPORT names a file.
struct Reporter {
  Reporter() = default;
  Reporter(const Reporter&) = delete;
  Reporter& operator=(const Reporter&) = delete;
  ~Reporter() {
    const char* file = std::getenv("LINETRACK_ALLOC_REPORT");
    if (file == nullptr || *file == '\0') {
      return;
    }
    const LinetrackAllocCounts c = linetrack_alloc_probe_counts();
    FILE* f = std::fopen(file, "a");
    if (f == nullptr) {
      return;
    }
    std::fprintf(f,
                 "alloc-probe pid=%d threads=%llu malloc=%llu calloc=%llu realloc=%llu "
                 "memalign=%llu new=%llu free=%llu c_allocators=%s\n",
                 static_cast<int>(getpid()), static_cast<unsigned long long>(c.threads),
                 static_cast<unsigned long long>(c.malloc_calls),
                 static_cast<unsigned long long>(c.calloc_calls),
                 static_cast<unsigned long long>(c.realloc_calls),
                 static_cast<unsigned long long>(c.memalign_calls),
                 static_cast<unsigned long long>(c.new_calls),
                 static_cast<unsigned long long>(c.free_calls),
                 c.c_allocators_counted ? "counted" : "sanitizer");
    std::fclose(f);
  }
};
const Reporter g_reporter;

}  // namespace

extern "C" {

void linetrack_alloc_probe_count_this_thread(bool on) {
  t_asked = on;
  if (on) {
    mark_watched();
  }
}

LinetrackAllocCounts linetrack_alloc_probe_counts() {
  LinetrackAllocCounts c{};
  c.malloc_calls = g_malloc.load(std::memory_order_relaxed);
  c.calloc_calls = g_calloc.load(std::memory_order_relaxed);
  c.realloc_calls = g_realloc.load(std::memory_order_relaxed);
  c.memalign_calls = g_memalign.load(std::memory_order_relaxed);
  c.new_calls = g_new.load(std::memory_order_relaxed);
  c.free_calls = g_free.load(std::memory_order_relaxed);
  c.threads = g_threads.load(std::memory_order_relaxed);
  c.c_allocators_counted = LINETRACK_PROBE_C_ALLOCATORS != 0;
  return c;
}

void linetrack_alloc_probe_reset() {
  for (auto* a : {&g_malloc, &g_calloc, &g_realloc, &g_memalign, &g_new, &g_free}) {
    a->store(0, std::memory_order_relaxed);
  }
}

// The loop thread names itself `lt-loop` when its set-up is done and renames itself when the
// executive returns: that is the window counted.
int pthread_setname_np(pthread_t thread, const char* name) {
  using Fn = int (*)(pthread_t, const char*);
  static Fn real = reinterpret_cast<Fn>(dlsym(RTLD_NEXT, "pthread_setname_np"));
  if (pthread_equal(thread, pthread_self()) != 0) {
    t_named = std::strcmp(name, "lt-loop") == 0;
    if (t_named) {
      mark_watched();
    }
  }
  return real != nullptr ? real(thread, name) : ENOSYS;
}

#if LINETRACK_PROBE_C_ALLOCATORS
void* malloc(std::size_t n) {
  note(g_malloc);
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t size) {
  note(g_calloc);
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t n) {
  note(g_realloc);
  return __libc_realloc(p, n);
}
void free(void* p) {
  if (p != nullptr) {
    note(g_free);
  }
  __libc_free(p);
}
int posix_memalign(void** out, std::size_t align, std::size_t n) {
  note(g_memalign);
  if (align < sizeof(void*) || (align & (align - 1)) != 0) {
    return EINVAL;
  }
  void* p = __libc_memalign(align, n);
  if (p == nullptr) {
    return ENOMEM;
  }
  *out = p;
  return 0;
}
void* aligned_alloc(std::size_t align, std::size_t n) {
  note(g_memalign);
  return __libc_memalign(align, n);
}
void* memalign(std::size_t align, std::size_t n) {
  note(g_memalign);
  return __libc_memalign(align, n);
}
void* valloc(std::size_t n) {
  note(g_memalign);
  return __libc_valloc(n);
}
void* pvalloc(std::size_t n) {
  note(g_memalign);
  return __libc_pvalloc(n);
}
#endif
}

// NOLINTBEGIN(readability-inconsistent-declaration-parameter-name)
void* operator new(std::size_t n) { return new_or_throw(n, 0); }
void* operator new[](std::size_t n) { return new_or_throw(n, 0); }
void* operator new(std::size_t n, const std::nothrow_t&) noexcept { return new_or_null(n, 0); }
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept { return new_or_null(n, 0); }
void* operator new(std::size_t n, std::align_val_t a) {
  return new_or_throw(n, static_cast<std::size_t>(a));
}
void* operator new[](std::size_t n, std::align_val_t a) {
  return new_or_throw(n, static_cast<std::size_t>(a));
}
void* operator new(std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return new_or_null(n, static_cast<std::size_t>(a));
}
void* operator new[](std::size_t n, std::align_val_t a, const std::nothrow_t&) noexcept {
  return new_or_null(n, static_cast<std::size_t>(a));
}
void operator delete(void* p) noexcept { delete_counted(p); }
void operator delete[](void* p) noexcept { delete_counted(p); }
void operator delete(void* p, std::size_t) noexcept { delete_counted(p); }
void operator delete[](void* p, std::size_t) noexcept { delete_counted(p); }
void operator delete(void* p, std::align_val_t) noexcept { delete_counted(p); }
void operator delete[](void* p, std::align_val_t) noexcept { delete_counted(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { delete_counted(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { delete_counted(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { delete_counted(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { delete_counted(p); }
void operator delete(void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  delete_counted(p);
}
void operator delete[](void* p, std::align_val_t, const std::nothrow_t&) noexcept {
  delete_counted(p);
}
// NOLINTEND(readability-inconsistent-declaration-parameter-name)
