// The far side of the trigger test on gpio-sim, through the kernel's sysfs interface only (not
// libgpiod, not our code): plays the camera. Polls the trigger output line's level; on each
// rising level it answers with a strobe edge on the input line after a delay (by switching the
// simulated pull), except for the pulses it is told to skip. Prints what it saw and did, with
// CLOCK_MONOTONIC stamps, for the host to check the association against.
//   linetrack-gpio-peer SIMDIR OUT_LINE IN_LINE DELAY_US SECONDS [SKIP,SKIP,...]
#include <fcntl.h>
#include <time.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <set>
#include <sstream>
#include <string>

namespace {

long long now_ns() {
  timespec t{};
  clock_gettime(CLOCK_MONOTONIC, &t);
  return static_cast<long long>(t.tv_sec) * 1000000000LL + t.tv_nsec;
}

void sleep_ns(long long ns) {
  const timespec t{static_cast<time_t>(ns / 1000000000LL), static_cast<long>(ns % 1000000000LL)};
  nanosleep(&t, nullptr);
}

bool write_file(const std::string& path, const char* text) {
  const int fd = ::open(path.c_str(), O_WRONLY);
  if (fd < 0) {
    return false;
  }
  const auto n = static_cast<ssize_t>(std::string(text).size());
  const bool ok = ::write(fd, text, static_cast<size_t>(n)) == n;
  ::close(fd);
  return ok;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 6) {
    std::fprintf(stderr, "usage: %s SIMDIR OUT_LINE IN_LINE DELAY_US SECONDS [SKIP,...]\n",
                 argv[0]);
    return 2;
  }
  const std::string dir = argv[1];
  const std::string value = dir + "/sim_gpio" + argv[2] + "/value";
  const std::string pull = dir + "/sim_gpio" + argv[3] + "/pull";
  const long long delay = std::atoll(argv[4]) * 1000LL;
  const long long end = now_ns() + static_cast<long long>(std::atof(argv[5]) * 1e9);
  std::set<long> skip;
  if (argc > 6) {
    std::stringstream ss(argv[6]);
    for (std::string item; std::getline(ss, item, ',');) {
      skip.insert(std::atol(item.c_str()));
    }
  }
  const int fd = ::open(value.c_str(), O_RDONLY);
  if (fd < 0 || !write_file(pull, "pull-down")) {
    std::fprintf(stderr, "gpio-peer: cannot open %s or %s\n", value.c_str(), pull.c_str());
    return 1;
  }
  long pulses = 0;
  long edges = 0;
  char prev = '0';
  while (now_ns() < end) {
    char c = '0';
    if (::pread(fd, &c, 1, 0) != 1) {
      std::fprintf(stderr, "gpio-peer: cannot read %s\n", value.c_str());
      return 1;
    }
    if (c == '1' && prev == '0') {
      const long long seen = now_ns();
      const long i = pulses++;
      std::printf("PEER-PULSE %ld %lld\n", i, seen);
      if (skip.count(i) == 0) {
        sleep_ns(delay - (now_ns() - seen));
        const long long before = now_ns();
        write_file(pull, "pull-up");
        const long long after = now_ns();
        ++edges;
        std::printf("PEER-EDGE %ld %lld %lld\n", i, before, after);
        sleep_ns(500000);
        write_file(pull, "pull-down");
      } else {
        std::printf("PEER-SKIP %ld\n", i);
      }
    }
    prev = c;
    sleep_ns(200000);
  }
  std::printf("PEER-DONE pulses %ld edges %ld\n", pulses, edges);
  ::close(fd);
  return 0;
}
