#include "linetrack/drivers/can/socketcan_bus.hpp"

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstring>
#include <stdexcept>

namespace linetrack::drivers::can {

SocketCanBus::SocketCanBus(const std::string& interface, const std::vector<CanFilter>& filters)
    : interface_(interface) {
  fd_ = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
  if (fd_ < 0) {
    throw std::runtime_error("CAN interface '" + interface +
                             "': no SocketCAN in this kernel (socket: " + std::strerror(errno) +
                             ")");
  }
  ifreq ifr{};
  std::strncpy(ifr.ifr_name, interface.c_str(), IFNAMSIZ - 1);
  if (::ioctl(fd_, SIOCGIFINDEX, &ifr) < 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("CAN interface '" + interface + "' not found (" + why + ")");
  }
  std::vector<can_filter> f;
  f.reserve(filters.size());
  for (const CanFilter& c : filters) {
    f.push_back(can_filter{c.value, c.mask | CAN_EFF_FLAG | CAN_RTR_FLAG});
  }
  // Kernel receive stamps: a frame's arrival is known even when the reader ran late.
  const int on = 1;
  if (::setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof(on)) < 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("CAN interface '" + interface + "': SO_TIMESTAMPNS: " + why);
  }
  const can_err_mask_t errors = CAN_ERR_MASK;
  if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FILTER, f.data(),
                   static_cast<socklen_t>(f.size() * sizeof(can_filter))) < 0 ||
      ::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &errors, sizeof(errors)) < 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("CAN interface '" + interface + "': filters: " + why);
  }
  sockaddr_can addr{};
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) < 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("CAN interface '" + interface + "': bind: " + why);
  }
}

SocketCanBus::~SocketCanBus() {
  if (fd_ >= 0) {
    ::close(fd_);
  }
}

bool SocketCanBus::send_rt(const CanFrame& frame) noexcept {
  can_frame f{};
  f.can_id = frame.id & CAN_SFF_MASK;
  f.can_dlc = frame.dlc;
  std::memcpy(f.data, frame.data.data(), 8);
  const ssize_t n = ::write(fd_, &f, sizeof(f));
  if (n != static_cast<ssize_t>(sizeof(f))) {
    if (errno == ENETDOWN || errno == ENODEV || errno == ENXIO) {
      down_ = true;
    }
    return false;
  }
  return true;
}

bool SocketCanBus::receive_rt(CanFrame& frame, std::chrono::nanoseconds timeout) noexcept {
  pollfd p{fd_, POLLIN, 0};
  const auto ns = std::max<std::int64_t>(0, timeout.count());
  const timespec ts{static_cast<time_t>(ns / 1'000'000'000), static_cast<long>(ns % 1'000'000'000)};
  const int r = ::ppoll(&p, 1, &ts, nullptr);
  if (r <= 0) {
    return false;
  }
  if ((p.revents & (POLLERR | POLLHUP)) != 0) {
    down_ = true;
  }
  can_frame f{};
  iovec iov{&f, sizeof(f)};
  alignas(cmsghdr) std::array<char, CMSG_SPACE(sizeof(timespec))> control{};
  msghdr msg{};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control.data();
  msg.msg_controllen = control.size();
  const ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
  if (n != static_cast<ssize_t>(sizeof(f))) {
    if (n < 0 && (errno == ENETDOWN || errno == ENODEV)) {
      down_ = true;
    }
    return false;
  }
  timespec mono{};
  clock_gettime(CLOCK_MONOTONIC, &mono);
  const auto to_ns = [](const timespec& t) {
    return std::chrono::seconds(t.tv_sec) + std::chrono::nanoseconds(t.tv_nsec);
  };
  frame.stamp = to_ns(mono);
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
      // The kernel stamps on CLOCK_REALTIME: mapped into CLOCK_MONOTONIC by the two clocks'
      // offset right now (a clock step between reception and here would shift it; never into
      // the future: the stamp is capped at now).
      timespec rx{};
      std::memcpy(&rx, CMSG_DATA(c), sizeof(rx));
      timespec real{};
      clock_gettime(CLOCK_REALTIME, &real);
      // A realtime clock step between reception and here could map it arbitrarily far back:
      // a stamp older than 100 ms is not believed (the reading is then the arrival bound).
      const std::chrono::nanoseconds mapped = to_ns(rx) - (to_ns(real) - to_ns(mono));
      if (mapped > frame.stamp - std::chrono::milliseconds(100)) {
        frame.stamp = std::min(frame.stamp, mapped);
      }
    }
  }
  frame.error = (f.can_id & CAN_ERR_FLAG) != 0;
  frame.id = frame.error ? (f.can_id & CAN_ERR_MASK) : (f.can_id & CAN_SFF_MASK);
  frame.dlc = f.can_dlc;
  std::memcpy(frame.data.data(), f.data, 8);
  if (frame.error && (frame.id & CAN_ERR_BUSOFF) != 0) {
    down_ = true;
  }
  return true;
}

}  // namespace linetrack::drivers::can
