// The service side of a run against a peer that speaks systemd's notification protocol: a
// datagram socket at NOTIFY_SOCKET, as systemd's manager listens on. The supervision alone with
// a progress counter the test drives, then the real binary under the same peer.
#include "linetrack/firmware/service.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

namespace linetrack::firmware {
namespace {

using ::testing::HasSubstr;
using namespace std::chrono_literals;

/// The service manager's end: a bound AF_UNIX datagram socket; NOTIFY_SOCKET points at it. A
/// thread receives all the time, as the manager does (a datagram socket's queue holds only ~10
/// messages: a sender to a full queue blocks).
class NotifyPeer {
 public:
  NotifyPeer() {
    path_ = (std::filesystem::temp_directory_path() /
             ("lt-notify-" + std::to_string(::getpid()) + "-" + std::to_string(++count_)))
                .string();
    std::filesystem::remove(path_);
    fd_ = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof(a.sun_path), "%s", path_.c_str());
    EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
    timeval tv{0, 20'000};
    (void)::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    t0_ = std::chrono::steady_clock::now();
    receiver_ = std::thread([this] {
      char buf[4096];
      while (!quit_.load()) {
        const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
        if (n > 0) {
          const std::lock_guard<std::mutex> lock(mutex_);
          if (std::string_view(buf, static_cast<std::size_t>(n)) == kMark) {
            ++marks_;  // the test's own marker (drain), not the notifier's
            continue;
          }
          messages_.emplace_back(buf, static_cast<std::size_t>(n));
          at_.push_back(std::chrono::duration_cast<std::chrono::milliseconds>(
              std::chrono::steady_clock::now() - t0_));
        }
      }
    });
  }
  ~NotifyPeer() {
    quit_ = true;
    receiver_.join();
    ::close(fd_);
    std::filesystem::remove(path_);
  }
  NotifyPeer(const NotifyPeer&) = delete;
  NotifyPeer& operator=(const NotifyPeer&) = delete;
  [[nodiscard]] const std::string& path() const { return path_; }
  /// The messages sent before this call and not returned before. Not what happened to arrive:
  /// a marker datagram is sent to the socket and waited for (with patience), and datagrams on
  /// one socket queue in the order they were sent, so every one sent before is in.
  std::vector<std::string> drain() {
    std::uint64_t want = 0;
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      want = marks_ + 1;
    }
    const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::snprintf(a.sun_path, sizeof(a.sun_path), "%s", path_.c_str());
    EXPECT_EQ(
        ::sendto(fd, kMark.data(), kMark.size(), 0, reinterpret_cast<sockaddr*>(&a), sizeof(a)),
        static_cast<ssize_t>(kMark.size()));
    ::close(fd);
    for (int i = 0; i < 6000; ++i) {
      {
        const std::lock_guard<std::mutex> lock(mutex_);
        if (marks_ >= want) {
          break;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    const std::lock_guard<std::mutex> lock(mutex_);
    EXPECT_GE(marks_, want) << "the marker never came back";
    std::vector<std::string> out;
    for (std::size_t i = taken_; i < messages_.size(); ++i) {
      out.push_back(messages_[i]);
    }
    taken_ = messages_.size();
    return out;
  }
  /// Everything received, with its arrival time since the peer was made.
  std::vector<std::pair<std::chrono::milliseconds, std::string>> all() {
    const std::lock_guard<std::mutex> lock(mutex_);
    std::vector<std::pair<std::chrono::milliseconds, std::string>> out;
    for (std::size_t i = 0; i < messages_.size(); ++i) {
      out.emplace_back(at_[i], messages_[i]);
    }
    return out;
  }

 private:
  static inline int count_ = 0;
  std::string path_;
  int fd_ = -1;
  std::chrono::steady_clock::time_point t0_;
  std::atomic<bool> quit_{false};
  std::mutex mutex_;
  std::vector<std::string> messages_;
  std::vector<std::chrono::milliseconds> at_;
  std::size_t taken_ = 0;
  std::uint64_t marks_ = 0;
  static constexpr std::string_view kMark = "LT-TEST-MARK";
  std::thread receiver_;
};

int count_with(const std::vector<std::string>& msgs, const std::string& what) {
  int n = 0;
  for (const std::string& m : msgs) {
    n += m.find(what) != std::string::npos ? 1 : 0;
  }
  return n;
}

class ServiceTest : public ::testing::Test {
 protected:
  void TearDown() override {
    ::unsetenv("NOTIFY_SOCKET");
    ::unsetenv("WATCHDOG_USEC");
    ::unsetenv("WATCHDOG_PID");
  }
  void serve(const NotifyPeer& peer, const char* watchdog_usec) {
    ::setenv("NOTIFY_SOCKET", peer.path().c_str(), 1);
    if (watchdog_usec != nullptr) {
      ::setenv("WATCHDOG_USEC", watchdog_usec, 1);
      ::setenv("WATCHDOG_PID", std::to_string(::getpid()).c_str(), 1);
    }
  }
};

TEST_F(ServiceTest, InactiveWithoutTheServiceManager) {
  const ServiceNotifier n;
  EXPECT_FALSE(n.active());
  std::atomic<bool> done{false};
  // Returns at once: nothing to supervise for (the caller joins the loop).
  const SupervisionReport r = supervise_loop(
      n, [] { return std::uint64_t{0}; }, done, nullptr);
  EXPECT_FALSE(r.ready_sent);
}

TEST_F(ServiceTest, ReadyOnlyOnceTheLoopRunsAndTheWatchdogOnlyWhileItAdvances) {
  NotifyPeer peer;
  serve(peer, "40000");  // WatchdogSec=40ms
  const ServiceNotifier n;
  ASSERT_TRUE(n.active());
  EXPECT_EQ(n.watchdog_interval(), 40ms);
  std::atomic<std::uint64_t> progress{0};
  std::atomic<bool> done{false};
  std::atomic<bool> stop{false};
  SupervisionReport report;
  std::thread supervisor([&] {
    report = supervise_loop(
        n, [&] { return progress.load(); }, done, &stop);
  });
  // A loop that has not completed a cycle (still setting up, waiting for the robot): neither
  // READY nor a single watchdog ping.
  std::this_thread::sleep_for(200ms);
  EXPECT_TRUE(peer.drain().empty());
  // The loop runs: READY, then pings while it advances.
  for (int i = 0; i < 40; ++i) {
    progress.fetch_add(1);
    std::this_thread::sleep_for(10ms);
  }
  const std::vector<std::string> running = peer.drain();
  ASSERT_FALSE(running.empty());
  EXPECT_THAT(running.front(), HasSubstr("READY=1"));
  EXPECT_EQ(count_with(running, "READY=1"), 1);
  EXPECT_GE(count_with(running, "WATCHDOG=1"), 1);
  // The loop stalls: from here at most the ping for the last advance (and one still on its way
  // to the peer) may arrive, however late the supervisor runs; a supervisor that pinged without
  // progress would send ~20 in these 400 ms.
  (void)peer.drain();
  std::this_thread::sleep_for(400ms);
  EXPECT_LE(count_with(peer.drain(), "WATCHDOG=1"), 2);
  // It resumes: pings again; a stop request is announced once.
  for (int i = 0; i < 20; ++i) {
    progress.fetch_add(1);
    std::this_thread::sleep_for(10ms);
  }
  stop = true;
  std::this_thread::sleep_for(100ms);
  done = true;
  supervisor.join();
  const std::vector<std::string> resumed = peer.drain();
  EXPECT_GE(count_with(resumed, "WATCHDOG=1"), 1);
  EXPECT_EQ(count_with(resumed, "STOPPING=1"), 1);
  EXPECT_TRUE(report.ready_sent);
  EXPECT_TRUE(report.stopping_sent);
}

TEST_F(ServiceTest, AWatchdogForAnotherProcessIsNotOurs) {
  NotifyPeer peer;
  ::setenv("NOTIFY_SOCKET", peer.path().c_str(), 1);
  ::setenv("WATCHDOG_USEC", "40000", 1);
  ::setenv("WATCHDOG_PID", std::to_string(::getpid() + 1).c_str(), 1);
  const ServiceNotifier n;
  EXPECT_TRUE(n.active());
  EXPECT_EQ(n.watchdog_interval(), 0us);
}

struct Child {
  int status = 0;
  std::string out;
  std::string err;
  std::vector<std::string> notes;             // what the peer received
  std::vector<std::chrono::milliseconds> at;  // when, after READY arrived (negative: before)
  bool ready = false;
};

/// The real binary as systemd starts it: NOTIFY_SOCKET and the watchdog in its environment.
/// SIGTERM @p term_after (0: none) and SIGKILL @p kill_after (as the manager does when the
/// watchdog expires) after READY arrived, so that a slow start on a loaded machine shifts
/// nothing; at the latest 60 s after the start.
Child run_service(NotifyPeer& peer, const std::vector<std::string>& args,
                  std::chrono::milliseconds term_after, std::chrono::milliseconds kill_after) {
  const auto dir = std::filesystem::temp_directory_path();
  const std::string out = (dir / ("lt-svc-out-" + std::to_string(::getpid()))).string();
  const std::string err = (dir / ("lt-svc-err-" + std::to_string(::getpid()))).string();
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (std::freopen(out.c_str(), "w", stdout) == nullptr ||
        std::freopen(err.c_str(), "w", stderr) == nullptr) {
      std::_Exit(126);
    }
    ::setenv("NOTIFY_SOCKET", peer.path().c_str(), 1);
    ::setenv("WATCHDOG_USEC", "200000", 1);
    ::setenv("WATCHDOG_PID", std::to_string(::getpid()).c_str(), 1);
    std::vector<char*> argv;
    std::string bin = LINETRACK_BINARY;
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (std::string& a : copy) {
      argv.push_back(a.data());
    }
    argv.push_back(nullptr);
    ::execv(bin.c_str(), argv.data());
    std::_Exit(127);
  }
  Child c;
  const auto t0 = std::chrono::steady_clock::now();
  std::chrono::milliseconds ready_at{0};  // on the peer's clock
  bool termed = false;
  bool ended = false;
  while (!ended) {
    std::this_thread::sleep_for(20ms);
    if (!c.ready) {
      for (const auto& [at, m] : peer.all()) {
        if (m.find("READY=1") != std::string::npos) {
          c.ready = true;
          ready_at = at;
        }
      }
    }
    const auto since_ready = std::chrono::duration_cast<std::chrono::milliseconds>(
                                 std::chrono::steady_clock::now() - t0) -
                             ready_at;
    if (c.ready && !termed && term_after.count() > 0 && since_ready >= term_after) {
      ::kill(pid, SIGTERM);
      termed = true;
    }
    if ((c.ready && since_ready >= kill_after) || std::chrono::steady_clock::now() - t0 > 60s) {
      ::kill(pid, SIGKILL);
    }
    ended = ::waitpid(pid, &c.status, WNOHANG) == pid;
  }
  (void)peer.drain();  // the child has ended: every datagram it sent is received after this
  for (auto& [at, m] : peer.all()) {
    c.notes.push_back(m);
    c.at.push_back(at - ready_at);
  }
  std::stringstream so;
  so << std::ifstream(out).rdbuf();
  std::stringstream se;
  se << std::ifstream(err).rdbuf();
  c.out = so.str();
  c.err = se.str();
  std::filesystem::remove(out);
  std::filesystem::remove(err);
  return c;
}

TEST_F(ServiceTest, TheRunIsReadyFedAndStopsUnderControlOnSigterm) {
  NotifyPeer peer;
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  const Child c = run_service(peer, {"run", "-c", cfg, "--realtime", "--json", "--duration", "30"},
                              1500ms, 60s);
  ASSERT_TRUE(WIFEXITED(c.status)) << c.err;
  EXPECT_EQ(WEXITSTATUS(c.status), 0) << c.err;  // systemctl stop: a controlled stop, exit 0
  EXPECT_EQ(count_with(c.notes, "READY=1"), 1);
  EXPECT_GE(count_with(c.notes, "WATCHDOG=1"), 1);
  EXPECT_EQ(count_with(c.notes, "STOPPING=1"), 1);
  EXPECT_THAT(c.out, HasSubstr("\"stopped_by_signal\":true"));
}

TEST_F(ServiceTest, AStalledLoopStopsFeedingTheWatchdog) {
  NotifyPeer peer;
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  // The loop stalls at cycle 25 (slot 25 of its grid: 0.5 s after its first cycle, READY) for
  // good; the process lives on until killed 4 s after READY, as systemd kills it when the
  // watchdog (here 0.2 s) expires. A loop running the whole time pings every 0.1 s up to the
  // end (the test below); this one must have gone silent long before: no ping in the last 2 s.
  const Child c = run_service(peer,
                              {"run", "-c", cfg, "--realtime", "--duration", "30", "--set",
                               "loop.fault_injection.stall_at_cycle=25"},
                              0ms, 4s);
  EXPECT_TRUE(WIFSIGNALED(c.status)) << c.err;  // it never ended by itself
  EXPECT_EQ(count_with(c.notes, "READY=1"), 1) << c.err;
  int pings = 0;
  int late = 0;
  for (std::size_t i = 0; i < c.notes.size(); ++i) {
    if (c.notes[i].find("WATCHDOG=1") != std::string::npos) {
      ++pings;
      late += c.at[i] > 2s ? 1 : 0;
    }
  }
  EXPECT_GE(pings, 1);  // it was fed while the loop ran
  EXPECT_EQ(late, 0);
  // Every ping needs an advance of the loop: never more than its 25 cycles.
  EXPECT_LE(pings, 25);
}

TEST_F(ServiceTest, TheCheckAboveSeesARunningLoop) {
  // The same check on a loop that does not stall (the fault left out) must see late pings:
  // the assertion above can fail.
  NotifyPeer peer;
  const std::string cfg = std::string(LINETRACK_SOURCE_DIR) + "/config/sim-paper.yaml";
  const Child c = run_service(peer, {"run", "-c", cfg, "--realtime", "--duration", "30"}, 0ms, 4s);
  int late = 0;
  for (std::size_t i = 0; i < c.notes.size(); ++i) {
    late += c.notes[i].find("WATCHDOG=1") != std::string::npos && c.at[i] > 2s ? 1 : 0;
  }
  EXPECT_GT(late, 0);
}

}  // namespace
}  // namespace linetrack::firmware
