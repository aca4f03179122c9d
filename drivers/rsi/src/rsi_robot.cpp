#include "linetrack/drivers/rsi/rsi_robot.hpp"

#include <arpa/inet.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <numbers>
#include <sstream>

namespace linetrack::drivers::rsi {
namespace {

constexpr double kDegPerRad = 180.0 / std::numbers::pi;
// Controllers report ASPos with 4 decimals: two roundings of 0.5e-4 deg apart at most.
constexpr double kHoldToleranceDeg = 2e-4;

std::chrono::nanoseconds clock_ns(clockid_t id) noexcept {
  timespec ts{};
  clock_gettime(id, &ts);
  return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
}

sockaddr_in make_address(const std::string& ip, std::uint16_t port, const char* what) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  if (inet_pton(AF_INET, ip.c_str(), &a.sin_addr) != 1) {
    throw RsiError(std::string(what) + ": '" + ip + "' is not an IPv4 address");
  }
  return a;
}

std::string where(const EthernetConfig& e, int line, const std::string& tag) {
  return e.file + ":" + std::to_string(line) + ": " + tag;
}

}  // namespace

const char* to_string(CorrectionMode m) noexcept {
  return m == CorrectionMode::kAbsolute ? "absolute" : "relative";
}

double RsiStats::latency_percentile_us(double p) const noexcept {
  std::uint64_t total = 0;
  for (const std::uint32_t b : latency_bins) {
    total += b;
  }
  if (total == 0) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  const auto rank = static_cast<std::uint64_t>(std::ceil(p * static_cast<double>(total)));
  std::uint64_t seen = 0;
  for (std::size_t i = 0; i < latency_bins.size(); ++i) {
    seen += latency_bins[i];
    if (seen >= std::max<std::uint64_t>(rank, 1)) {
      if (i + 1 == latency_bins.size()) {
        return static_cast<double>(latency_max.count()) * 1e-3;
      }
      return static_cast<double>(i + 1) * 10.0;  // upper edge of the bin
    }
  }
  return static_cast<double>(latency_max.count()) * 1e-3;
}

RsiRobot::RsiRobot(const RsiRobotConfig& config)
    : config_(config), scanner_(config.ethernet), writer_(config.ethernet) {
  const EthernetConfig& e = config_.ethernet;
  if (config_.period.count() % 1'000'000 != 0 || config_.period.count() <= 0) {
    throw RsiError("loop.period_s: the robot's IPOC counts whole milliseconds; " +
                   std::to_string(static_cast<double>(config_.period.count()) * 1e-9) +
                   " s is not a whole number of them");
  }
  period_ms_ = config_.period.count() / 1'000'000;
  if (e.only_send) {
    throw RsiError(e.file + ": ONLYSEND is TRUE: the controller would not take corrections");
  }
  if (!e.sends("DEF_AIPos")) {
    throw RsiError(e.file + ": SEND: DEF_AIPos is missing (the loop needs the axis positions)");
  }
  if (!e.sends("DEF_ASPos")) {
    // Without the controller's own setpoint the driver cannot tell a hold of the controller
    // (a late reply) from a correction it took: the loop's next setpoint would jump.
    throw RsiError(e.file +
                   ": SEND: DEF_ASPos is missing: the driver needs the controller's setpoint to "
                   "continue without a jump after a late reply" +
                   (config_.mode == CorrectionMode::kRelative
                        ? " (and relative corrections are computed against it)"
                        : ""));
  }
  if (writer_.values() > values_.size()) {
    throw RsiError(e.file + ": RECEIVE: more than " + std::to_string(values_.size()) + " elements");
  }
  // Every receive element must be one the driver fills: the six corrections or the stop flag.
  for (const ReceiveElement& r : e.receive) {
    const bool correction = r.element == config_.correction_element && r.attribute.size() == 2 &&
                            r.attribute[0] == 'A' && r.attribute[1] >= '1' && r.attribute[1] <= '6';
    const bool stop = !config_.stop_tag.empty() && r.tag == config_.stop_tag;
    if (!correction && !stop) {
      throw RsiError(where(e, r.line, r.tag) +
                     ": a receive element linetrack does not fill "
                     "(robot.rsi.correction_element is '" +
                     config_.correction_element + "', robot.rsi.stop_tag '" + config_.stop_tag +
                     "')");
    }
    if (correction) {
      // eq.: see the file comment; the required HOLDON depends on the mode.
      const bool want = config_.mode == CorrectionMode::kAbsolute;
      if (r.holdon != want) {
        throw RsiError(where(e, r.line, r.tag) + ": HOLDON=" + (r.holdon ? "1" : "0") +
                       " with robot.rsi.mode " + to_string(config_.mode) + ": needs HOLDON=" +
                       (want ? "1 (HOLDON=0 resets an absolute correction after a late reply "
                               "and throws the arm back to the start pose)"
                             : "0 (HOLDON=1 repeats the last increment after a late reply "
                               "and keeps the arm moving)"));
      }
    }
  }
  for (std::size_t j = 0; j < kJoints; ++j) {
    const std::string tag = config_.correction_element + ".A" + std::to_string(j + 1);
    slot_[j] = writer_.slot_of(tag);
    if (slot_[j] < 0) {
      throw RsiError(e.file + ": RECEIVE: " + tag + " is missing (robot.rsi.correction_element '" +
                     config_.correction_element + "' needs A1..A6)");
    }
  }
  if (!config_.stop_tag.empty()) {
    stop_slot_ = writer_.slot_of(config_.stop_tag);
    if (stop_slot_ < 0) {
      throw RsiError(e.file + ": RECEIVE: " + config_.stop_tag +
                     " is missing (robot.rsi.stop_tag; \"\" for none)");
    }
  }
  for (const double s : config_.axis_sign) {
    if (s != 1.0 && s != -1.0) {
      throw RsiError("robot.rsi.axis_sign: each must be 1 or -1");
    }
  }
  controller_ = make_address(config_.controller_address, 0, "robot.rsi.controller_address");
  const std::string listen = config_.listen_address.empty() ? e.ip_number : config_.listen_address;
  const sockaddr_in local = make_address(listen, e.port, "robot.rsi.listen_address");
  fd_ = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd_ < 0) {
    throw RsiError(std::string("RSI socket: ") + std::strerror(errno));
  }
  const int one = 1;
  if (setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof(one)) != 0 ||
      bind(fd_, reinterpret_cast<const sockaddr*>(&local), sizeof(local)) != 0) {
    const int err = errno;
    close(fd_);
    fd_ = -1;
    throw RsiError("RSI socket on " + listen + ":" + std::to_string(e.port) + " (" + e.file +
                   ": IP_NUMBER/PORT, robot.rsi.listen_address): " + std::strerror(err));
  }
}

RsiRobot::~RsiRobot() {
  if (keeper_running_) {
    take_over_rt();
  }
  if (keeper_.joinable()) {
    keeper_.join();
  }
  if (fd_ >= 0) {
    close(fd_);
  }
}

std::chrono::nanoseconds RsiRobot::now() const noexcept { return clock_ns(CLOCK_MONOTONIC); }

RsiRobot::Receive RsiRobot::receive_one(std::chrono::nanoseconds deadline, bool wait) noexcept {
  if (wait) {
    while (true) {
      // A deadline that passed still takes what is queued (the ppoll below returns at once).
      const std::chrono::nanoseconds left = std::max(deadline - now(), std::chrono::nanoseconds(0));
      pollfd p{fd_, POLLIN, 0};
      timespec ts{};
      ts.tv_sec = static_cast<time_t>(left.count() / 1'000'000'000);
      ts.tv_nsec = static_cast<long>(left.count() % 1'000'000'000);
      const int r = ppoll(&p, 1, &ts, nullptr);
      if (r > 0) {
        break;
      }
      if (r == 0) {
        return Receive::kTimeout;
      }
      if (errno != EINTR) {
        return Receive::kTimeout;
      }
    }
  }
  alignas(cmsghdr) std::array<char, CMSG_SPACE(sizeof(timespec)) + 64> control{};
  iovec iov{rx_.data(), rx_.size()};
  msghdr m{};
  m.msg_name = &incoming_from_;
  m.msg_namelen = sizeof(incoming_from_);
  m.msg_iov = &iov;
  m.msg_iovlen = 1;
  m.msg_control = control.data();
  m.msg_controllen = control.size();
  const ssize_t n = recvmsg(fd_, &m, MSG_DONTWAIT | MSG_TRUNC);
  if (n < 0) {
    return Receive::kTimeout;  // nothing queued (EAGAIN), or an error the next wait sees again
  }
  // The kernel's receive stamp is CLOCK_REALTIME: mapped into CLOCK_MONOTONIC by the two
  // clocks' offset read right now (a step of the wall clock between the two reads is the only
  // error, and it would show as one packet's jitter).
  const std::chrono::nanoseconds mono = now();
  incoming_stamp_ = mono;
  for (cmsghdr* c = CMSG_FIRSTHDR(&m); c != nullptr; c = CMSG_NXTHDR(&m, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
      timespec ts{};
      std::memcpy(&ts, CMSG_DATA(c), sizeof(ts));
      const std::chrono::nanoseconds real =
          std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
      const std::chrono::nanoseconds stamp = mono - (clock_ns(CLOCK_REALTIME) - real);
      incoming_stamp_ = std::min(stamp, mono);
    }
  }
  if (incoming_from_.sin_addr.s_addr != controller_.sin_addr.s_addr) {
    ++stats_.foreign;
    return Receive::kRefused;
  }
  if (static_cast<std::size_t>(n) > kMaxDatagramBytes || (m.msg_flags & MSG_TRUNC) != 0) {
    ++stats_.oversize;
    return Receive::kRefused;
  }
  ScanError error;
  if (scanner_.scan_rt(std::span<const char>(rx_.data(), static_cast<std::size_t>(n)), incoming_,
                       error) != ScanResult::kOk) {
    ++stats_.malformed;
    stats_.last_scan_error = error;
    return Receive::kRefused;
  }
  return Receive::kPacket;
}

bool RsiRobot::take_packet() noexcept {
  const std::int64_t d = incoming_.ipoc - last_ipoc_;
  if (d == 0) {
    ++stats_.duplicated;
    return false;
  }
  if (d < 0) {
    ++stats_.reordered;
    return false;
  }
  if (d % period_ms_ != 0) {
    ++stats_.irregular_ipoc;
  }
  const std::int64_t steps = std::max<std::int64_t>(1, (d + period_ms_ / 2) / period_ms_);
  stats_.lost += static_cast<std::uint64_t>(steps - 1);
  if (have_current_) {
    ++stats_.stale;  // a newer one replaces the packet in hand before it was answered
  }
  previous_aspos_deg_ = current_.setpoint_axes_deg;
  previous_ipoc_ = current_.ipoc;
  current_ = incoming_;
  current_from_ = incoming_from_;
  current_stamp_ = incoming_stamp_;
  last_ipoc_ = current_.ipoc;
  last_rx_ = current_stamp_;
  clock_.add_rt(current_.ipoc, current_stamp_);
  published_clock_.back() = clock_.mapping();
  (void)published_clock_.publish();  // the newest wins: a trigger that did not look loses none
  ++stats_.packets;
  if (current_.has_delay) {
    stats_.robot_delay = current_.delay;
  }
  have_current_ = true;
  joints_fresh_ = true;
  return true;
}

void RsiRobot::note_setup_pose() noexcept {
  setup_axes_deg_ = current_.actual_axes_deg;
  setup_setpoint_deg_ = current_.setpoint_axes_deg;
  setup_has_setpoint_ = current_.has_setpoint_axes;
  setup_stamp_ = clock_.to_monotonic(current_.ipoc);
  setup_have_ = true;
}

void RsiRobot::keep_alive() noexcept {
  // Until the loop takes over: every packet answered with a zero correction (absolute: the
  // last one), so that the controller counts no late replies while the application sets up.
  while (!handover_.load(std::memory_order_acquire)) {
    const Receive r = receive_one(now() + std::chrono::milliseconds(1), true);
    if (r == Receive::kPacket && take_packet()) {
      send_hold_rt();
      const std::lock_guard<std::mutex> lock(setup_mutex_);
      note_setup_pose();
    }
  }
  keeper_done_.store(true, std::memory_order_release);
}

void RsiRobot::take_over_rt() noexcept {
  handover_.store(true, std::memory_order_release);
  // Bounded: the keeper's ppoll lasts 1 ms, a packet's handling microseconds.
  while (!keeper_done_.load(std::memory_order_acquire)) {
    sched_yield();
  }
  keeper_running_ = false;
  have_current_ = false;  // the keeper answered the packet in hand
  joints_fresh_ = false;
  // The keeper's packets were cycles too: the loop's next tick follows the newest of them (a
  // first wait without a packet must not return a tick from before the set-up or the park,
  // which would make the next packet look like a jump of that whole time).
  last_tick_ = std::max(last_tick_, (last_ipoc_ - ipoc0_ + period_ms_ / 2) / period_ms_);
  loop_tick0_pending_ = true;
}

CycleGrid RsiRobot::cycle_grid() const noexcept {
  const IpocMapping m = clock_.mapping();
  return CycleGrid{m.to_monotonic(ipoc0_ + loop_tick0_ * period_ms_), config_.period, m.drift};
}

CycleWake RsiRobot::wait_cycle_rt() noexcept {
  if (keeper_running_) {
    take_over_rt();
  }
  if (have_current_) {
    ++stats_.unanswered;
    have_current_ = false;
  }
  const std::chrono::nanoseconds deadline = last_rx_ + config_.period + config_.period / 2;
  bool got = false;
  while (!got) {
    const Receive r = receive_one(deadline, true);
    if (r == Receive::kTimeout) {
      break;
    }
    if (r == Receive::kRefused) {
      continue;
    }
    const std::int64_t tick = (incoming_.ipoc - ipoc0_ + period_ms_ / 2) / period_ms_;
    if (tick <= last_tick_ && incoming_.ipoc > last_ipoc_) {
      // The packet of a cycle the loop already ran without it (it came late): answered now with
      // the setpoint that cycle computed, late for the controller but better than its hold.
      (void)take_packet();
      ++stats_.late_packets;
      joints_fresh_ = false;
      answer_late_rt(tick);
      have_current_ = false;
      continue;
    }
    got = take_packet();
  }
  if (got) {
    // Drain: a newer packet already queued makes this one stale (never answered).
    while (true) {
      const Receive r = receive_one(std::chrono::nanoseconds(0), false);
      if (r == Receive::kTimeout) {
        break;
      }
      if (r == Receive::kPacket) {
        (void)take_packet();
      }
    }
    consecutive_missing_ = 0;
    has_pending_ = false;
    const std::int64_t tick = (current_.ipoc - ipoc0_ + period_ms_ / 2) / period_ms_;
    last_tick_ = std::max(tick, last_tick_ + 1);
    if (loop_tick0_pending_) {
      loop_tick0_ = last_tick_;
      loop_tick0_pending_ = false;
    }
    return CycleWake{last_tick_, clock_.to_monotonic(current_.ipoc), true};
  }
  ++stats_.missing;
  ++consecutive_missing_;
  stats_.max_consecutive_missing = std::max(stats_.max_consecutive_missing, consecutive_missing_);
  if (consecutive_missing_ >= config_.max_missing && !faulted_) {
    faulted_ = true;
    stats_.stopped_by_missing = true;
  }
  ++last_tick_;
  if (loop_tick0_pending_) {
    loop_tick0_ = last_tick_;
    loop_tick0_pending_ = false;
  }
  // The next wait ends 1.5 cycles after this one's nominal packet, and lasts a cycle at least
  // (a loop that fell behind must not count the robot's next packets missing unwaited for).
  last_rx_ = std::max(last_rx_ + config_.period, now() - config_.period / 2);
  has_pending_ = false;
  return CycleWake{last_tick_, clock_.to_monotonic(ipoc0_ + last_tick_ * period_ms_), false};
}

DriverStatus RsiRobot::read_joints_rt(JointSample& sample) noexcept {
  if (keeper_running_) {
    // Before the loop runs (its start pose, set-up time: the keeper thread owns the socket).
    const std::lock_guard<std::mutex> lock(setup_mutex_);
    if (!setup_have_) {
      return DriverStatus::kNoData;
    }
    for (std::size_t j = 0; j < kJoints; ++j) {
      sample.position[j] =
          config_.axis_sign[j] * (setup_axes_deg_[j] + config_.axis_offset_deg[j]) / kDegPerRad;
    }
    if (setup_has_setpoint_) {
      // Held by the set-up thread's replies: standing (the actual axes may still settle).
      sample.has_demand = true;
      for (std::size_t j = 0; j < kJoints; ++j) {
        sample.demand_position[j] = config_.axis_sign[j] *
                                    (setup_setpoint_deg_[j] + config_.axis_offset_deg[j]) /
                                    kDegPerRad;
        sample.demand_velocity[j] = 0.0;
      }
    }
    sample.stamp = setup_stamp_;
    return DriverStatus::kOk;
  }
  if (faulted_) {
    return DriverStatus::kFault;
  }
  if (!joints_fresh_) {
    return DriverStatus::kNoData;
  }
  joints_fresh_ = false;
  for (std::size_t j = 0; j < kJoints; ++j) {
    sample.position[j] = config_.axis_sign[j] *
                         (current_.actual_axes_deg[j] + config_.axis_offset_deg[j]) / kDegPerRad;
  }
  // The robot sampled its axes at its IPOC: that instant on our clock.
  sample.stamp = clock_.to_monotonic(current_.ipoc);
  sample.clock = DeviceClockSample{current_.ipoc, current_stamp_, clock_.drift_ppm()};
  if (current_.has_setpoint_axes) {
    // The controller's setpoint now (ASPos): what it took from our last reply, or what its
    // HOLDON rule kept when that reply came too late. The loop and the cell's check continue
    // from it after a cycle without a packet.
    sample.has_demand = true;
    for (std::size_t j = 0; j < kJoints; ++j) {
      sample.demand_position[j] = config_.axis_sign[j] *
                                  (current_.setpoint_axes_deg[j] + config_.axis_offset_deg[j]) /
                                  kDegPerRad;
    }
    const std::array<double, kJoints> v = controller_velocity_deg_s();
    for (std::size_t j = 0; j < kJoints; ++j) {
      sample.demand_velocity[j] = config_.axis_sign[j] * v[j] / kDegPerRad;
    }
    // The packet before this one got no reply (it was stale behind this one, or never came):
    // the controller held for that cycle, even if it stands where the loop commanded last.
    const bool gap = current_.ipoc - answered_ipoc_ != period_ms_;
    if (computed_since_read_ &&
        (gap || !same_setpoint(current_.setpoint_axes_deg, last_computed_deg_))) {
      // Not what the loop commanded last (a reply too late, a packet that never came and so no
      // reply, a late packet answered by the driver): the controller's setpoint is elsewhere and
      // the loop continues from it, at the velocity the controller's own setpoints show.
      ++stats_.controller_holds;
      sample.drives_moved_on = true;
      sample.moved_periods = 0.0;
    }
  }
  computed_since_read_ = false;
  return DriverStatus::kOk;
}

std::size_t RsiRobot::write_reply(std::span<const double> corrections_deg, bool stop) noexcept {
  for (std::size_t j = 0; j < kJoints; ++j) {
    values_[static_cast<std::size_t>(slot_[j])] = corrections_deg[j];
  }
  if (stop_slot_ >= 0) {
    values_[static_cast<std::size_t>(stop_slot_)] = stop ? 1.0 : 0.0;
  }
  std::array<char, kMaxDatagramBytes> out{};
  const std::size_t n = writer_.write_rt(
      current_.ipoc, std::span<const double>(values_.data(), writer_.values()), out);
  if (n == 0) {
    return 0;
  }
  // Never a reply to a stale IPOC: late enough that the robot's next packet may be queued, look.
  const std::chrono::nanoseconds t = now();
  if (t - current_stamp_ > config_.period - config_.period / 8) {
    char probe = 0;
    if (recv(fd_, &probe, 1, MSG_PEEK | MSG_DONTWAIT) >= 0) {
      ++stats_.stale;
      return 0;
    }
  }
  sockaddr_in to = controller_;
  to.sin_port = current_from_.sin_port;  // the controller's sending port
  if (sendto(fd_, out.data(), n, MSG_DONTWAIT, reinterpret_cast<const sockaddr*>(&to),
             sizeof(to)) != static_cast<ssize_t>(n)) {
    return 0;
  }
  const std::chrono::nanoseconds latency = now() - current_stamp_;
  answered_ipoc_ = current_.ipoc;
  ++stats_.replies;
  stats_.late_replies += latency > config_.reply_budget ? 1 : 0;
  stats_.latency_max = std::max(stats_.latency_max, latency);
  const auto bin = static_cast<std::size_t>(std::clamp<std::int64_t>(
      latency.count() / 10'000, 0, static_cast<std::int64_t>(RsiStats::kLatencyBins) - 1));
  ++stats_.latency_bins[bin];
  return n;
}

bool RsiRobot::same_setpoint(const std::array<double, kJoints>& a,
                             const std::array<double, kJoints>& b) noexcept {
  for (std::size_t j = 0; j < kJoints; ++j) {
    if (std::abs(a[j] - b[j]) > kHoldToleranceDeg) {
      return false;
    }
  }
  return true;
}

std::array<double, kJoints> RsiRobot::controller_velocity_deg_s() const noexcept {
  // ASPos of two consecutive packets: the controller's setpoint velocity. After an IPOC gap the
  // packets in between got no reply, so the controller's HOLDON rule stood its setpoint still
  // for the last cycle at least (absolute: the correction kept; relative: a zero increment).
  std::array<double, kJoints> v{};
  if (current_.ipoc - previous_ipoc_ == period_ms_) {
    for (std::size_t j = 0; j < kJoints; ++j) {
      v[j] = (current_.setpoint_axes_deg[j] - previous_aspos_deg_[j]) /
             (static_cast<double>(period_ms_) * 1e-3);
    }
  }
  return v;
}

void RsiRobot::answer_late_rt(std::int64_t tick) noexcept {
  // The pending setpoint continues the setpoint the loop computed before it: answered only if
  // the controller took that one (its ASPos shows it). Otherwise the controller is elsewhere (it
  // held after an earlier late reply) and the pending setpoint would jump from there: the answer
  // continues the controller's own setpoint at its own velocity instead (no acceleration).
  if (has_pending_ && pending_tick_ == tick) {
    has_pending_ = false;
    if (same_setpoint(current_.setpoint_axes_deg, pending_base_deg_)) {
      (void)send_setpoint_rt(pending_);
      return;
    }
  }
  ++stats_.late_extrapolated;
  if (faulted_ || finished_) {
    send_hold_rt();
    return;
  }
  const std::array<double, kJoints> v = controller_velocity_deg_s();
  const double t = static_cast<double>(period_ms_) * 1e-3;
  std::array<double, kJoints> c{};
  for (std::size_t j = 0; j < kJoints; ++j) {
    const double next = current_.setpoint_axes_deg[j] + v[j] * t;
    if (std::abs(next - start_deg_[j]) > config_.correction_max_total_deg) {
      send_hold_rt();  // at the edge of the correction range: stand there
      return;
    }
    c[j] = config_.mode == CorrectionMode::kAbsolute ? next - start_deg_[j] : v[j] * t;
  }
  if (write_reply(c, false) != 0 && config_.mode == CorrectionMode::kAbsolute) {
    last_sent_deg_ = c;
  }
  have_current_ = false;
}

void RsiRobot::send_hold_rt() noexcept {
  // Where the controller's setpoint is (its ASPos): absolute, that correction again; relative, a
  // zero increment. Not the last correction sent: the controller may not have taken it.
  std::array<double, kJoints> c{};
  if (config_.mode == CorrectionMode::kAbsolute) {
    for (std::size_t j = 0; j < kJoints; ++j) {
      c[j] = current_.setpoint_axes_deg[j] - start_deg_[j];
    }
    last_sent_deg_ = c;
  }
  (void)write_reply(c, faulted_ || finished_);
  have_current_ = false;
}

DriverStatus RsiRobot::send_setpoint_rt(const JointSetpoint& setpoint) noexcept {
  std::array<double, kJoints> cmd{};
  bool finite = true;
  for (std::size_t j = 0; j < kJoints; ++j) {
    // q = sign x (A + offset) / (180 / pi)  =>  A = sign x q x 180 / pi - offset
    cmd[j] = config_.axis_sign[j] * setpoint.position[j] * kDegPerRad - config_.axis_offset_deg[j];
    finite = finite && std::isfinite(cmd[j]);
  }
  if (!have_current_) {
    if (finite) {
      // No packet for this cycle (yet): kept for the packet if it comes late, with the setpoint
      // it continues (the controller's, if it took the last one).
      pending_ = setpoint;
      pending_base_deg_ = last_computed_deg_;
      has_pending_ = true;
      pending_tick_ = last_tick_;
      last_computed_deg_ = cmd;
      computed_since_read_ = true;
    }
    return DriverStatus::kNoData;
  }
  if (finite) {
    last_computed_deg_ = cmd;  // where the loop believes the controller's setpoint goes
    computed_since_read_ = true;
  }
  std::array<double, kJoints> c{};
  bool ok = finite;
  for (std::size_t j = 0; j < kJoints && ok; ++j) {
    const double total = cmd[j] - start_deg_[j];
    if (config_.mode == CorrectionMode::kAbsolute) {
      c[j] = total;  // relative to the setpoint at RSI start
      ok = std::abs(c[j] - last_sent_deg_[j]) <= config_.correction_max_step_deg;
    } else {
      c[j] = cmd[j] - current_.setpoint_axes_deg[j];  // this cycle's increment
      ok = std::abs(c[j]) <= config_.correction_max_step_deg;
    }
    ok = ok && std::abs(total) <= config_.correction_max_total_deg;
  }
  if (!ok || faulted_ || finished_) {
    // After a fault the last correction is held whatever the loop computes (its braking may
    // have gone on while no packet came): only a refusal of a live setpoint counts.
    stats_.refused_setpoints += ok || faulted_ || finished_ ? 0 : 1;
    send_hold_rt();
    return DriverStatus::kFault;
  }
  if (write_reply(c, false) == 0) {
    have_current_ = false;
    return DriverStatus::kNoData;
  }
  if (config_.mode == CorrectionMode::kAbsolute) {
    last_sent_deg_ = c;
  }
  have_current_ = false;
  return DriverStatus::kOk;
}

void RsiRobot::start() {
  const std::chrono::nanoseconds deadline = now() + config_.connect_timeout;
  int taken = 0;
  std::int64_t step = 0;
  while (taken < 3) {
    const Receive r = receive_one(deadline, true);
    if (r == Receive::kTimeout) {
      std::ostringstream m;
      m << "no robot packet from " << config_.controller_address << " on port "
        << config_.ethernet.port << " within "
        << static_cast<double>(config_.connect_timeout.count()) * 1e-9
        << " s (robot.rsi.connect_timeout_s; is RSI_ON running with " << config_.ethernet.file
        << "?";
      if (stats_.foreign + stats_.malformed + stats_.oversize > 0) {
        m << " refused: " << stats_.foreign << " from other senders, " << stats_.malformed
          << " malformed";
        if (stats_.malformed > 0) {
          m << " (last: " << rsi::to_string(stats_.last_scan_error.result) << " "
            << stats_.last_scan_error.name() << " at byte " << stats_.last_scan_error.offset << ")";
        }
        m << ", " << stats_.oversize << " oversize";
      }
      m << ")";
      throw RsiError(m.str());
    }
    if (r != Receive::kPacket) {
      continue;
    }
    if (taken == 0) {
      ipoc0_ = incoming_.ipoc;
      last_ipoc_ = incoming_.ipoc - period_ms_;
      start_deg_ =
          incoming_.has_setpoint_axes ? incoming_.setpoint_axes_deg : incoming_.actual_axes_deg;
      last_computed_deg_ = start_deg_;
    } else {
      const std::int64_t d = incoming_.ipoc - last_ipoc_;
      if (d <= 0) {
        continue;  // a duplicate or reordered one: not evidence of the cycle
      }
      if (step == 0 || d < step) {
        step = d;
      }
    }
    (void)take_packet();
    send_hold_rt();  // a zero correction: the arm stands until the loop runs
    ++taken;
  }
  if (step != period_ms_) {
    throw RsiError("loop.period_s is " + std::to_string(static_cast<double>(period_ms_) * 1e-3) +
                   " s but the robot's IPOC advances by " + std::to_string(step) +
                   " ms per packet: set loop.period_s to the robot's cycle (" +
                   std::to_string(static_cast<double>(step) * 1e-3) +
                   " s; RSI_ON #IPO_FAST is 4 ms, #IPO 12 ms)");
  }
  last_tick_ = (last_ipoc_ - ipoc0_) / period_ms_;
  stats_.lost = 0;
  note_setup_pose();
  keeper_running_ = true;
  keeper_ = std::thread([this] {
    (void)pthread_setname_np(pthread_self(), "lt-rsi-setup");
    keep_alive();
  });
}

bool RsiRobot::take_clock_mapping(IpocMapping& out) noexcept {
  if (!published_clock_.try_take_rt()) {
    return false;
  }
  out = published_clock_.front();
  return true;
}

bool RsiRobot::park() {
  if (keeper_running_) {
    return true;  // parked already (or the loop never ran)
  }
  if (finished_ || faulted_) {
    return false;
  }
  if (keeper_.joinable()) {
    keeper_.join();
  }
  if (have_current_) {
    send_hold_rt();  // the loop's last packet, if it went unanswered
  }
  // The next loop starts afresh: nothing pending from this one, no setpoint it computed.
  has_pending_ = false;
  computed_since_read_ = false;
  consecutive_missing_ = 0;
  {
    const std::lock_guard<std::mutex> lock(setup_mutex_);
    note_setup_pose();
  }
  handover_.store(false, std::memory_order_release);
  keeper_done_.store(false, std::memory_order_release);
  keeper_running_ = true;
  keeper_ = std::thread([this] {
    (void)pthread_setname_np(pthread_self(), "lt-rsi-setup");
    keep_alive();
  });
  return true;
}

void RsiRobot::finish(int packets) noexcept {
  if (keeper_running_) {
    take_over_rt();  // the loop never ran
  }
  if (keeper_.joinable()) {
    keeper_.join();
  }
  finished_ = true;
  for (int i = 0; i < packets; ++i) {
    const CycleWake w = wait_cycle_rt();
    if (!w.arrived) {
      break;
    }
    send_hold_rt();
  }
}

std::string RsiRobot::fault_text() const {
  if (stats_.stopped_by_missing) {
    return "RSI: " + std::to_string(config_.max_missing) +
           " robot packets in a row did not come (robot.rsi.max_missing): the controller "
           "stopped RSI or the network failed";
  }
  if (stats_.refused_setpoints > 0) {
    return "RSI: " + std::to_string(stats_.refused_setpoints) +
           " setpoints refused (not finite, or beyond robot.rsi.correction_max_step_deg / "
           "correction_max_total_deg): the last correction was held";
  }
  return {};
}

}  // namespace linetrack::drivers::rsi
