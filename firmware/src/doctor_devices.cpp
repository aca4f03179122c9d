// doctor's device checks: the robot interface (the CAN bus and its bit rate, the RSI NIC), the
// camera (the V4L2 node opened as the loop opens it, the GigE camera asked on its interface) and
// the trigger's GPIO chip and lines. A device node that exists is opened as the loop would open
// it, so the user's rights and the device's formats are what is checked, not a file mode.
#include <arpa/inet.h>
#include <ifaddrs.h>
#include <linux/ethtool.h>
#include <linux/sockios.h>
#include <net/if.h>
#include <netinet/in.h>
#include <netlink/route/link.h>
#include <netlink/route/link/can.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>

#include "doctor_checks.hpp"
#include "linetrack/drivers/camera/aravis_camera.hpp"
#include "linetrack/drivers/camera/v4l2_camera.hpp"
#include "linetrack/drivers/trigger/gpiod_trigger.hpp"

namespace linetrack::firmware {
namespace {

using namespace detail;  // NOLINT(google-build-using-namespace)

/// The NIC to the robot controller: it holds the address RSI listens on, its link is up, its
/// IRQs stay off the loop's CPU and it does not hold packets back (interrupt coalescing).
void check_rsi_nic(DoctorReport& r, const AppConfig& c, const std::string& root,
                   const DoctorOptions& o) {
  const drivers::rsi::RsiRobotConfig& rsi = c.rsi.robot;
  const std::string address =
      rsi.listen_address.empty() ? rsi.ethernet.ip_number : rsi.listen_address;
  const std::string nic = o.interface_of ? o.interface_of(address) : std::string();
  if (nic.empty()) {
    add(r, "device.rsi", CheckLevel::kFail,
        "no interface holds " + address + " (the address the controller sends to, " +
            c.rsi.config_file + " IP_NUMBER or robot.rsi.listen_address)",
        "ip addr add " + address + "/24 dev <nic to the controller> (the RSI network, apart " +
            "from the KLI one), persisted in /etc/network/interfaces.d/");
    return;
  }
  if (nic == "lo") {
    add(r, "device.rsi", CheckLevel::kPass,
        address + " on loopback (the controller simulator on this machine)");
    return;
  }
  const std::string oper = read_line(root, "sys/class/net/" + nic + "/operstate").value_or("?");
  if (oper != "up") {
    add(r, "device.rsi", CheckLevel::kFail, address + " is on " + nic + ", whose link is " + oper,
        "the cable to the controller; ip link set " + nic + " up");
  } else {
    add(r, "device.rsi", CheckLevel::kPass, address + " on " + nic + ", link up");
  }
  // The NIC's IRQs (lines of /proc/interrupts that name it) and where they may run.
  std::ifstream irqs(root + "/proc/interrupts");
  std::string line;
  std::vector<std::string> on_loop;
  std::vector<std::string> all;
  while (std::getline(irqs, line)) {
    if (line.find(nic) == std::string::npos) {
      continue;
    }
    const std::size_t colon = line.find(':');
    const std::string irq = line.substr(0, colon);
    const std::string n = irq.substr(irq.find_first_not_of(' '));
    all.push_back(n);
    const std::string aff = read_line(root, "proc/irq/" + n + "/smp_affinity_list").value_or("");
    if (c.executive.cpu >= 0 && in_cpu_list(aff, c.executive.cpu)) {
      on_loop.push_back(n + " (" + aff + ")");
    }
  }
  if (all.empty()) {
    add(r, "device.rsi_irq", CheckLevel::kWarn, "no IRQ of " + nic + " in /proc/interrupts",
        "grep " + nic + " /proc/interrupts; pin its IRQ off loop.cpu");
  } else if (!on_loop.empty()) {
    const std::string list = join(on_loop);
    add(r, "device.rsi_irq", CheckLevel::kWarn,
        "IRQ " + list + " of " + nic + " may run on loop.cpu " + std::to_string(c.executive.cpu) +
            ": its IRQ thread (FIFO 50) below the loop waits for the loop, the robot's packet "
            "with it",
        "echo <another CPU> > /proc/irq/N/smp_affinity_list at boot, or keep it there with its "
        "thread above loop.priority: chrt -f -p " +
            std::to_string(std::min(99, c.executive.priority + 1)) + " $(pgrep irq/N-)");
  } else {
    const std::string list = join(all);
    add(r, "device.rsi_irq", CheckLevel::kPass,
        "IRQ " + list + " of " + nic +
            (c.executive.cpu >= 0 ? " off loop.cpu " + std::to_string(c.executive.cpu)
                                  : std::string(" (no loop.cpu set)")));
  }
  const std::optional<std::uint32_t> usecs =
      o.rx_coalesce_usecs ? o.rx_coalesce_usecs(nic) : std::nullopt;
  if (!usecs) {
    add(r, "device.rsi_coalescing", CheckLevel::kWarn,
        "the interrupt coalescing of " + nic + " is not readable", "ethtool -c " + nic);
  } else if (*usecs > 0) {
    add(r, "device.rsi_coalescing", CheckLevel::kWarn,
        nic + " holds received packets up to " + std::to_string(*usecs) +
            " us before its interrupt (rx-usecs): that much of the reply budget is gone",
        "ethtool -C " + nic + " rx-usecs 0 (persist it: a udev rule or a post-up line)");
  } else {
    add(r, "device.rsi_coalescing", CheckLevel::kPass, nic + " rx-usecs 0");
  }
}

/// The drives' bus: it exists, is up, and runs at the drives' bit rate (a vcan has none).
void check_can(DoctorReport& r, const AppConfig& c, const std::string& root,
               const DoctorOptions& o) {
  const std::string dev = c.canopen.interface;
  const std::string rate = std::to_string(c.canopen.bitrate);
  const std::string set_up = "ip link set " + dev + " down; ip link set " + dev +
                             " up type can bitrate " + rate + " (robot.canopen.bitrate)";
  const auto flags = read_line(root, "sys/class/net/" + dev + "/flags");
  if (!flags) {
    add(r, "device.can", CheckLevel::kFail, "CAN interface '" + dev + "' does not exist",
        "ip link add dev " + dev + " type vcan (a test bus), or load the adapter's driver");
    return;
  }
  const bool up = (std::strtoul(flags->c_str(), nullptr, 16) & 0x1U) != 0U;
  const std::optional<CanLink> link = o.can_link_of ? o.can_link_of(dev) : std::nullopt;
  const std::string kind = link ? link->kind : std::string();
  if (!up) {
    add(r, "device.can", CheckLevel::kFail, "CAN interface '" + dev + "' is down",
        kind == "vcan" ? "ip link set " + dev + " up" : set_up);
  } else if (!link) {
    add(r, "device.can", CheckLevel::kWarn,
        "'" + dev + "' up; its link is not readable over netlink (bit rate not checked)",
        "ip -details link show " + dev);
  } else if (kind == "vcan") {
    add(r, "device.can", CheckLevel::kPass,
        "'" + dev + "' up, a virtual bus (vcan: no bit rate; robot.canopen.bitrate " + rate +
            " is for a real bus)");
  } else if (kind != "can") {
    add(r, "device.can", CheckLevel::kFail,
        "'" + dev + "' is a " + (kind.empty() ? std::string("non-CAN") : kind) +
            " link, not a CAN controller",
        "robot.canopen.interface names the CAN adapter (ip -details link show type can)");
  } else if (!link->bitrate || *link->bitrate != c.canopen.bitrate) {
    add(r, "device.can", CheckLevel::kFail,
        "'" + dev + "' up at " +
            (link->bitrate ? std::to_string(*link->bitrate) + " bit/s"
                           : std::string("no bit rate")) +
            ", the drives at " + rate + " bit/s (robot.canopen.bitrate): nothing would be heard",
        set_up + ", persisted in /etc/network/interfaces.d/ or a systemd-networkd .network file");
  } else {
    add(r, "device.can", CheckLevel::kPass,
        "'" + dev + "' up at " + rate + " bit/s (robot.canopen.bitrate)");
  }
}

void check_v4l2(DoctorReport& r, const AppConfig& c, const std::string& root,
                const DoctorOptions& o) {
  const std::string dev = c.camera.v4l2.device;
  const std::string path =
      dev.empty() ? std::string() : root + dev.substr(dev.front() == '/' ? 1 : 0);
  if (dev.empty() || !is_char_device(path)) {
    add(r, "device.v4l2", CheckLevel::kFail, dev + " is not a character device",
        "v4l2-ctl --list-devices; set camera.v4l2.device; the user needs group video");
    return;
  }
  if (::access(path.c_str(), R_OK | W_OK) != 0) {
    add(r, "device.v4l2", CheckLevel::kFail, dev + " is not readable and writable by this user",
        "the service runs in group video (SupplementaryGroups=video); by hand: adduser <user> "
        "video, log in again");
    return;
  }
  const DeviceAnswer a = o.open_v4l2 ? o.open_v4l2(c) : DeviceAnswer{true, "not opened"};
  if (a.ok) {
    add(r, "device.v4l2", CheckLevel::kPass, dev + " opened as the loop opens it: " + a.text);
  } else {
    add(r, "device.v4l2", CheckLevel::kFail, a.text,
        "v4l2-ctl -d " + dev +
            " --list-formats-ext; camera.width_px/height_px and camera.v4l2.pixel_format as "
            "the device offers them; a busy device: is the cell running?");
  }
}

void check_gpio(DoctorReport& r, const AppConfig& c, const std::string& root,
                const DoctorOptions& o) {
  const std::string chip = c.trigger.gpiod.chip;
  const std::string path = chip.rfind("/dev/", 0) == 0 ? chip.substr(1) : "dev/" + chip;
  if (!is_char_device(root + path)) {
    add(r, "device.gpio", CheckLevel::kFail, "GPIO chip '" + chip + "' not found as /" + path,
        "gpiodetect; set trigger.chip");
    return;
  }
  if (::access((root + path).c_str(), R_OK | W_OK) != 0) {
    add(r, "device.gpio", CheckLevel::kFail,
        "/" + path + " is not readable and writable by this user",
        "the package's udev rule (60-linetrack.rules) gives the GPIO chips to group linetrack: "
        "udevadm trigger --subsystem-match=gpio; by hand: adduser <user> linetrack");
    return;
  }
  const DeviceAnswer a = o.open_gpio ? o.open_gpio(c) : DeviceAnswer{true, "not opened"};
  if (a.ok) {
    add(r, "device.gpio", CheckLevel::kPass, "/" + path + ": " + a.text);
  } else {
    add(r, "device.gpio", CheckLevel::kFail, a.text,
        "gpioinfo " + chip +
            " (which lines exist, which are used and by whom); "
            "trigger.output_line and trigger.strobe_line; a line in use: is the cell running?");
  }
}

/// The GigE camera is talked to on its own interface only: the route to it leaves there and it
/// answers there, asked without discovery.
void check_gige(DoctorReport& r, const AppConfig& c, const DoctorOptions& o) {
  const std::string& address = c.camera.aravis.device;
  const std::string& nic = c.camera.aravis.interface;
  if (nic.empty()) {
    add(r, "device.gige", CheckLevel::kWarn,
        "camera.aravis.interface is not set: the camera '" + address +
            "' is opened by GigE Vision discovery, which broadcasts on every interface (the "
            "plant network too); not looked for here",
        "camera.aravis.interface: the camera's NIC, camera.aravis.device: its IPv4 address");
    return;
  }
  const std::string via = o.route_of ? o.route_of(address) : std::string();
  if (via != nic) {
    add(r, "device.gige", CheckLevel::kFail,
        "packets to the camera " + address + " would leave through " +
            (via.empty() ? std::string("no interface") : via) + ", not " + nic +
            " (camera.aravis.interface)",
        "give " + nic + " an address in the camera's subnet (ip addr add <address>/24 dev " + nic +
            ") and no other interface a route to it (ip route get " + address + ")");
    return;
  }
  const DeviceAnswer a = o.ask_gige ? o.ask_gige(address, nic) : DeviceAnswer{};
  if (a.ok) {
    add(r, "device.gige", CheckLevel::kPass, a.text);
  } else {
    add(r, "device.gige", CheckLevel::kFail, a.text,
        "the camera's power and cable to " + nic + "; its IP address (the vendor's tool on " + nic +
            " alone, never a discovery on the plant network)");
  }
}

}  // namespace

namespace detail {

void check_devices(DoctorReport& r, const AppConfig& c, const std::string& root,
                   const DoctorOptions& o) {
  if (c.robot_interface == RobotInterfaceKind::kCanopen) {
    check_can(r, c, root, o);
  }
  if (c.robot_interface == RobotInterfaceKind::kRsi) {
    check_rsi_nic(r, c, root, o);
  }
  if (c.camera.kind == CameraKind::kV4l2) {
    check_v4l2(r, c, root, o);
  }
  if (c.camera.kind == CameraKind::kAravis) {
    check_gige(r, c, o);
  }
  if (c.trigger.kind == TriggerKind::kGpiod) {
    check_gpio(r, c, root, o);
  }
}

}  // namespace detail

std::string interface_holding(const std::string& address) {
  in_addr want{};
  if (inet_pton(AF_INET, address.c_str(), &want) != 1) {
    return {};
  }
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) {
    return {};
  }
  std::string name;
  for (const ifaddrs* a = list; a != nullptr; a = a->ifa_next) {
    if (a->ifa_addr != nullptr && a->ifa_addr->sa_family == AF_INET &&
        reinterpret_cast<const sockaddr_in*>(a->ifa_addr)->sin_addr.s_addr == want.s_addr) {
      name = a->ifa_name;
      break;
    }
  }
  freeifaddrs(list);
  return name;
}

std::optional<std::uint32_t> nic_rx_coalesce_usecs(const std::string& nic) {
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    return std::nullopt;
  }
  ethtool_coalesce ec{};
  ec.cmd = ETHTOOL_GCOALESCE;
  ifreq ifr{};
  std::snprintf(ifr.ifr_name, sizeof(ifr.ifr_name), "%s", nic.c_str());
  ifr.ifr_data = reinterpret_cast<char*>(&ec);
  const int rc = ::ioctl(fd, SIOCETHTOOL, &ifr);
  ::close(fd);
  if (rc != 0) {
    return std::nullopt;
  }
  return ec.rx_coalesce_usecs;
}

std::string route_interface(const std::string& address) {
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(3956);  // GVCP; connect(2) on UDP only looks the route up
  if (inet_pton(AF_INET, address.c_str(), &to.sin_addr) != 1) {
    return {};
  }
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    return {};
  }
  sockaddr_in local{};
  socklen_t len = sizeof(local);
  const bool ok = ::connect(fd, reinterpret_cast<const sockaddr*>(&to), sizeof(to)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&local), &len) == 0;
  ::close(fd);
  if (!ok) {
    return {};
  }
  char text[INET_ADDRSTRLEN] = {};
  inet_ntop(AF_INET, &local.sin_addr, text, sizeof(text));
  return interface_holding(text);
}

std::optional<CanLink> can_link(const std::string& name) {
  const std::unique_ptr<nl_sock, void (*)(nl_sock*)> sock(nl_socket_alloc(), nl_socket_free);
  if (!sock || nl_connect(sock.get(), NETLINK_ROUTE) != 0) {
    return std::nullopt;
  }
  rtnl_link* raw = nullptr;
  if (rtnl_link_get_kernel(sock.get(), 0, name.c_str(), &raw) < 0 || raw == nullptr) {
    return std::nullopt;
  }
  const std::unique_ptr<rtnl_link, void (*)(rtnl_link*)> link(raw, rtnl_link_put);
  CanLink out;
  const char* type = rtnl_link_get_type(link.get());
  out.kind = type != nullptr ? type : "";
  std::uint32_t bitrate = 0;
  if (rtnl_link_is_can(link.get()) != 0 && rtnl_link_can_get_bitrate(link.get(), &bitrate) == 0 &&
      bitrate > 0) {
    out.bitrate = bitrate;
  }
  return out;
}

DeviceAnswer open_v4l2_as_loop(const AppConfig& config) {
  try {
    const drivers::V4l2Camera camera(config.camera.v4l2);
    return {true, camera.description()};
  } catch (const std::exception& e) {
    return {false, e.what()};
  }
}

DeviceAnswer open_gpio_as_loop(const AppConfig& config) {
  const drivers::GpiodTriggerConfig& g = config.trigger.gpiod;
  try {
    const drivers::GpiodTrigger trigger(g);
    return {true, "line " + std::to_string(g.output_line) + " requested as output" +
                      (g.strobe_line >= 0
                           ? ", line " + std::to_string(g.strobe_line) + " for rising edges"
                           : std::string()) +
                      " (as the loop does), released"};
  } catch (const std::exception& e) {
    return {false, e.what()};
  }
}

DeviceAnswer ask_gige_camera(const std::string& address, const std::string& interface) {
  try {
    const drivers::GigeIdentity id = drivers::identify_gige_camera(address, interface);
    return {true, id.vendor + " " + id.model + " (serial " + id.serial + ") answers at " + address +
                      " on " + interface + " (asked from " + id.local_address + ", no discovery)"};
  } catch (const std::exception& e) {
    return {false, e.what()};
  }
}

}  // namespace linetrack::firmware
