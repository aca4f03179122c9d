#include "linetrack/drivers/rsi/controller_sim.hpp"

#include <arpa/inet.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <numbers>
#include <pugixml.hpp>
#include <sstream>

namespace linetrack::drivers::rsi {
namespace {

constexpr double kDegPerRad = 180.0 / std::numbers::pi;

std::chrono::nanoseconds mono_now() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::chrono::seconds(ts.tv_sec) + std::chrono::nanoseconds(ts.tv_nsec);
}

void sleep_until(std::chrono::nanoseconds t) {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(t.count() / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(t.count() % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

pugi::xml_attribute attr_any_case(const pugi::xml_node& n, const char* name) {
  for (pugi::xml_attribute a = n.first_attribute(); a; a = a.next_attribute()) {
    if (strcasecmp(a.name(), name) == 0) {
      return a;
    }
  }
  return {};
}

pugi::xml_node child_any_case(const pugi::xml_node& n, const std::string& name) {
  for (pugi::xml_node c = n.first_child(); c; c = c.next_sibling()) {
    if (c.type() == pugi::node_element && strcasecmp(c.name(), name.c_str()) == 0) {
      return c;
    }
  }
  return {};
}

}  // namespace

struct ControllerSim::Reply {
  std::int64_t ipoc = 0;
  std::array<double, kJoints> correction{};
  bool stop = false;
};

ControllerSim::ControllerSim(const ControllerSimConfig& config) : config_(config) {
  in_addr a{};
  if (inet_pton(AF_INET, config_.sensor_address.c_str(), &a) != 1 ||
      (ntohl(a.s_addr) >> 24) != 127) {
    throw RsiError("linetrack-robotsim sends on loopback only: '" + config_.sensor_address +
                   "' is not in 127.0.0.0/8");
  }
  if (config_.cycle.count() % 1'000'000 != 0) {
    throw RsiError("the controller's cycle is whole milliseconds (4 or 12)");
  }
  cycle_ms_ = config_.cycle.count() / 1'000'000;
  for (std::size_t j = 0; j < kJoints; ++j) {
    const std::string tag = config_.correction_element + ".A" + std::to_string(j + 1);
    const ReceiveElement* e = config_.ethernet.find_receive(tag);
    if (e == nullptr) {
      throw RsiError(config_.ethernet.file + ": RECEIVE: " + tag + " is missing");
    }
  }
  const double period_s = static_cast<double>(config_.cycle.count()) * 1e-9;
  // The reply to a packet takes effect at the controller's next cycle: one of the arm's dead
  // time cycles is that transport (as with the CANopen drives' SYNC latching).
  arm_ = sim::make_arm(config_.arm_model, config_.dynamics, config_.mujoco, period_s,
                       config_.substeps, 1);
  control::JointVector q0;
  for (std::size_t j = 0; j < kJoints; ++j) {
    q0[static_cast<Eigen::Index>(j)] = config_.initial_rad[j];
  }
  arm_->reset(q0);
  for (std::size_t j = 0; j < kJoints; ++j) {
    start_deg_[j] =
        config_.axis_sign[j] * config_.initial_rad[j] * kDegPerRad - config_.axis_offset_deg[j];
  }
  setpoint_deg_ = start_deg_;
  history_ = {start_deg_, start_deg_};
  fd_ = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  sockaddr_in local{};
  local.sin_family = AF_INET;
  local.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  local.sin_port = 0;
  if (fd_ < 0 || bind(fd_, reinterpret_cast<const sockaddr*>(&local), sizeof(local)) != 0) {
    throw RsiError(std::string("controller socket: ") + std::strerror(errno));
  }
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(config_.ethernet.port);
  to.sin_addr = a;
  if (connect(fd_, reinterpret_cast<const sockaddr*>(&to), sizeof(to)) != 0) {
    throw RsiError(std::string("controller socket: ") + std::strerror(errno));
  }
}

ControllerSim::~ControllerSim() {
  if (fd_ >= 0) {
    close(fd_);
  }
}

JointArray ControllerSim::position() const {
  const control::JointVector p = arm_->position();
  JointArray q{};
  for (std::size_t j = 0; j < kJoints; ++j) {
    q[j] = p[static_cast<Eigen::Index>(j)];
  }
  return q;
}

JointArray ControllerSim::setpoint() const {
  JointArray q{};
  for (std::size_t j = 0; j < kJoints; ++j) {
    q[j] = config_.axis_sign[j] * (setpoint_deg_[j] + config_.axis_offset_deg[j]) / kDegPerRad;
  }
  return q;
}

void ControllerSim::send_raw(const std::string& bytes) {
  // ECONNREFUSED (nobody listening yet) is the sensor's problem, not the controller's.
  (void)send(fd_, bytes.data(), bytes.size(), MSG_DONTWAIT);
}

void ControllerSim::send_packet(std::int64_t n, bool allow_faults) {
  const ControllerFaults& f = config_.faults;
  std::ostringstream p;
  p << std::fixed << std::setprecision(4) << "<Rob Type=\"KUKA\">\r\n";
  auto axes = [&](const char* name, const std::array<double, kJoints>& deg) {
    p << "  <" << name;
    for (std::size_t j = 0; j < kJoints; ++j) {
      p << " A" << j + 1 << "=\"" << deg[j] << "\"";
    }
    p << " />\r\n";
  };
  std::array<double, kJoints> actual{};
  const control::JointVector q = arm_->position();
  for (std::size_t j = 0; j < kJoints; ++j) {
    actual[j] = config_.axis_sign[j] * q[static_cast<Eigen::Index>(j)] * kDegPerRad -
                config_.axis_offset_deg[j];
  }
  if (config_.ethernet.sends("DEF_RIst")) {
    p << "  <RIst X=\"0.0\" Y=\"0.0\" Z=\"0.0\" A=\"0.0\" B=\"0.0\" C=\"0.0\" />\r\n";
  }
  if (config_.ethernet.sends("DEF_RSol")) {
    p << "  <RSol X=\"0.0\" Y=\"0.0\" Z=\"0.0\" A=\"0.0\" B=\"0.0\" C=\"0.0\" />\r\n";
  }
  axes("AIPos", actual);
  if (config_.ethernet.sends("DEF_ASPos")) {
    axes("ASPos", setpoint_deg_);
  }
  if (config_.ethernet.sends("DEF_Delay")) {
    p << "  <Delay D=\"" << delay_count_ << "\" />\r\n";
  }
  p << "  <IPOC>" << config_.ipoc_start + n * cycle_ms_ << "</IPOC>\r\n</Rob>\r\n";
  const std::string packet = p.str();
  if (!allow_faults) {
    send_raw(packet);
    ++stats_.packets_sent;
    return;
  }
  if (n == f.garbage_at) {
    send_raw("<Rob Type=\"KUKA\"><AIPos A1=\"1.0\" A2=<<garbage");
  }
  if (n == f.oversize_at) {
    send_raw(std::string(kMaxDatagramBytes + 100, ' '));
  }
  if (f.drop_from >= 0 && n >= f.drop_from &&
      (f.drop_count < 0 || n < f.drop_from + f.drop_count)) {
    return;
  }
  if (n == f.reorder_at) {
    held_packet_ = packet;  // leaves after the next one
    return;
  }
  if (n == f.delay_at) {
    sleep_until(mono_now() + f.delay);
  }
  send_raw(packet);
  ++stats_.packets_sent;
  if (n == f.duplicate_at) {
    send_raw(packet);
  }
  if (!held_packet_.empty() && n == f.reorder_at + 1) {
    send_raw(held_packet_);
    held_packet_.clear();
  }
}

bool ControllerSim::parse_reply(const char* data, std::size_t size, Reply& out) {
  pugi::xml_document doc;
  if (!doc.load_buffer(data, size)) {
    stats_.last_bad_reply = "not well-formed XML";
    return false;
  }
  const pugi::xml_node sen = doc.document_element();
  if (strcasecmp(sen.name(), "Sen") != 0) {
    stats_.last_bad_reply = std::string("root <") + sen.name() + ">, not <Sen>";
    return false;
  }
  if (config_.ethernet.sentype != attr_any_case(sen, "Type").value()) {
    stats_.last_bad_reply = std::string("Type '") + attr_any_case(sen, "Type").value() +
                            "' is not SENTYPE '" + config_.ethernet.sentype + "'";
    return false;
  }
  const pugi::xml_node ipoc = child_any_case(sen, "IPOC");
  if (!ipoc) {
    stats_.last_bad_reply = "no <IPOC>";
    return false;
  }
  out.ipoc = std::strtoll(ipoc.text().get(), nullptr, 10);
  const pugi::xml_node ak = child_any_case(sen, config_.correction_element);
  if (!ak) {
    stats_.last_bad_reply = "no <" + config_.correction_element + ">";
    return false;
  }
  for (std::size_t j = 0; j < kJoints; ++j) {
    std::string a = "A";
    a += std::to_string(j + 1);
    const pugi::xml_attribute v = attr_any_case(ak, a.c_str());
    char* end = nullptr;
    out.correction[j] = std::strtod(v.value(), &end);
    if (!v || end == v.value() || !std::isfinite(out.correction[j])) {
      stats_.last_bad_reply = config_.correction_element + "." + a + " missing or not a number";
      return false;
    }
  }
  if (!config_.stop_tag.empty()) {
    const pugi::xml_node s = child_any_case(sen, config_.stop_tag);
    out.stop = s && std::strtol(s.text().get(), nullptr, 10) != 0;
  }
  return true;
}

void ControllerSim::check_setpoint(const std::array<double, kJoints>& s, bool reaction) {
  if (history_n_ < 2) {
    ++history_n_;
    history_[1] = history_[0];
    history_[0] = s;
    return;
  }
  const double t = static_cast<double>(config_.cycle.count()) * 1e-9;
  for (std::size_t j = 0; j < kJoints; ++j) {
    if (config_.velocity_max[j] <= 0.0) {
      continue;
    }
    const double v = (s[j] - history_[0][j]) / kDegPerRad / t;
    const double v0 = (history_[0][j] - history_[1][j]) / kDegPerRad / t;
    const double a = (v - v0) / t;
    // A tolerance for the 6 decimals of the reply (1e-6 deg) and rounding.
    const bool bad = std::abs(v) > config_.velocity_max[j] * 1.001 + 1e-3 ||
                     std::abs(a) > config_.acceleration_max[j] * 1.001 + 1e-6 / kDegPerRad / t / t;
    if (bad) {
      std::int64_t& count = reaction ? stats_.reaction_violations : stats_.setpoint_violations;
      ++count;
      if (count <= 4) {  // the first few of each kind
        std::ostringstream m;
        m << (reaction ? "HOLDON reaction" : "correction") << " cycle " << stats_.cycles << " A"
          << j + 1 << ": " << v << " rad/s, " << a << " rad/s^2";
        stats_.violation_log.push_back(m.str());
      }
    }
  }
  history_[1] = history_[0];
  history_[0] = s;
}

void ControllerSim::run(const std::atomic<bool>& stop, std::int64_t max_cycles) {
  const ControllerFaults& f = config_.faults;
  const double rate = 1.0 + config_.drift_ppm * 1e-6;
  const std::chrono::nanoseconds t0 = mono_now() + config_.cycle;
  std::int64_t stall_shift = 0;  // cycles the stall took: the IPOC goes on (its clock does)
  bool holdon_corr = true;
  for (std::size_t j = 0; j < kJoints; ++j) {
    const std::string tag = config_.correction_element + ".A" + std::to_string(j + 1);
    holdon_corr = holdon_corr && config_.ethernet.find_receive(tag)->holdon;
  }
  std::array<double, kJoints> last_increment{};
  for (std::int64_t n = 0; !stop.load() && (max_cycles < 0 || n < max_cycles); ++n) {
    if (n == f.stall_at) {
      sleep_until(mono_now() + f.stall);
      stall_shift = f.stall / config_.cycle;
    }
    const std::int64_t c = n + (n >= f.stall_at && f.stall_at >= 0 ? stall_shift : 0);
    const auto tn = t0 + std::chrono::nanoseconds(static_cast<std::int64_t>(
                             static_cast<double>((c * config_.cycle).count()) * rate));
    sleep_until(tn);
    ++stats_.cycles;
    send_packet(c, true);
    const std::int64_t ipoc = config_.ipoc_start + c * cycle_ms_;
    // The reply to this packet, until the next cycle starts.
    const auto next = t0 + std::chrono::nanoseconds(static_cast<std::int64_t>(
                               static_cast<double>(((c + 1) * config_.cycle).count()) * rate));
    bool got = false;
    Reply reply;
    const std::chrono::nanoseconds sent = mono_now();
    while (true) {
      const std::chrono::nanoseconds left = next - mono_now();
      if (left.count() <= 0) {
        break;
      }
      pollfd p{fd_, POLLIN, 0};
      const int timeout_ms = static_cast<int>((left.count() + 999'999) / 1'000'000);
      if (poll(&p, 1, timeout_ms) <= 0) {
        continue;  // the loop condition re-checks the time
      }
      std::array<char, 8192> buf{};
      const ssize_t k = recv(fd_, buf.data(), buf.size(), MSG_DONTWAIT);
      if (k <= 0) {
        continue;
      }
      Reply r;
      if (!parse_reply(buf.data(), static_cast<std::size_t>(k), r)) {
        ++stats_.bad_replies;
        continue;
      }
      if (r.ipoc != ipoc) {
        ++stats_.stale_replies;  // an older packet's: the controller ignores it
        continue;
      }
      if (f.reply_window.count() > 0 && mono_now() - sent > f.reply_window) {
        answered_once_ = true;
        continue;  // too late for this controller: the cycle runs its HOLDON rule
      }
      answered_once_ = true;
      reply = r;
      got = true;
      break;
    }
    // The next cycle's setpoint: the reply's correction, or the HOLDON rule.
    std::array<double, kJoints> s = setpoint_deg_;
    bool reaction = false;
    if (got) {
      ++stats_.replies;
      consecutive_late_ = 0;
      if (config_.mode == CorrectionMode::kAbsolute) {
        correction_ = reply.correction;
        for (std::size_t j = 0; j < kJoints; ++j) {
          s[j] = start_deg_[j] + correction_[j];
        }
      } else {
        last_increment = reply.correction;
        for (std::size_t j = 0; j < kJoints; ++j) {
          s[j] += reply.correction[j];
        }
      }
      if (reply.stop) {
        stats_.stopped_by_sensor = true;
      }
    } else if (answered_once_) {
      ++stats_.late;
      ++delay_count_;
      ++consecutive_late_;
      ++stats_.holdon_cycles;
      reaction = true;
      if (config_.mode == CorrectionMode::kAbsolute) {
        if (!holdon_corr) {
          correction_.fill(0.0);  // HOLDON=0: reset (back towards the start pose)
        }
        for (std::size_t j = 0; j < kJoints; ++j) {
          s[j] = start_deg_[j] + correction_[j];
        }
      } else if (holdon_corr) {
        for (std::size_t j = 0; j < kJoints; ++j) {
          s[j] += last_increment[j];  // HOLDON=1: the last increment again
        }
      }
      const std::int64_t count =
          config_.timeout_rule == TimeoutRule::kConsecutive ? consecutive_late_ : delay_count_;
      if (count >= config_.timeout) {
        stats_.stopped_by_timeout = true;
      }
    }
    setpoint_deg_ = s;
    check_setpoint(s, reaction);
    control::JointVector target;
    for (std::size_t j = 0; j < kJoints; ++j) {
      target[static_cast<Eigen::Index>(j)] =
          config_.axis_sign[j] * (s[j] + config_.axis_offset_deg[j]) / kDegPerRad;
    }
    arm_->command(target);
    arm_->begin_cycle();
    for (std::size_t i = 0; i < config_.substeps; ++i) {
      arm_->substep();
    }
    if (stats_.stopped_by_timeout || stats_.stopped_by_sensor) {
      stats_.stop_cycle = n;
      break;  // RSI is off: no more packets
    }
  }
}

std::string ControllerSim::report() const {
  const ControllerSimStats& s = stats_;
  std::ostringstream m;
  m << "linetrack-robotsim: " << s.cycles << " cycles, " << s.packets_sent << " packets sent, "
    << s.replies << " replies in time, " << s.late << " late (Delay), " << s.stale_replies
    << " stale replies, " << s.bad_replies << " bad replies, " << s.setpoint_violations
    << " setpoint limit violations, " << s.reaction_violations << " reaction limit violations ("
    << s.holdon_cycles << " HOLDON cycles); RSI "
    << (s.stopped_by_timeout  ? "stopped by its Timeout"
        : s.stopped_by_sensor ? "stopped by the sensor's stop flag"
                              : "still on")
    << "; arm " << (config_.arm_model == sim::ArmModel::kMujoco ? "rigid-body (mujoco)" : "linear")
    << ";";
  if (!s.last_bad_reply.empty()) {
    m << " last bad reply: " << s.last_bad_reply << ";";
  }
  for (const std::string& v : s.violation_log) {
    m << " violation: " << v << ";";
  }
  return m.str();
}

}  // namespace linetrack::drivers::rsi
