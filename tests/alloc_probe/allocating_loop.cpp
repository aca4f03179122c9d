// The probe's negative control in the preloaded setting: a thread that names itself lt-loop
// and allocates; check_loop_allocations.sh --expect-allocations must see it.
#include <pthread.h>

#include <cstdlib>
#include <thread>
#include <vector>

int main() {
  std::thread([] {
    (void)pthread_setname_np(pthread_self(), "lt-loop");
    std::vector<int> v(100, 1);
    void* volatile p = std::malloc(32);
    std::free(p);
    return v[0];
  }).join();
  return 0;
}
