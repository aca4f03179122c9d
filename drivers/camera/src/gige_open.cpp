#include "gige_open.hpp"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <netinet/in.h>

#include <memory>

namespace linetrack::drivers {
namespace {

std::string take_message(GError* error) {
  std::string msg = error != nullptr && error->message != nullptr ? error->message : "no answer";
  if (error != nullptr) {
    g_error_free(error);
  }
  return msg;
}

struct GObjectUnref {
  void operator()(gpointer p) const noexcept { g_object_unref(p); }
};

/// The camera at @p address, opened from @p interface's own address: unicast GVCP to the
/// camera only, no discovery (which would broadcast on every interface). Throws CameraError.
ArvDevice* open_device_on(const std::string& address, const std::string& interface) {
  const std::string where = "camera '" + address + "' on " + interface;
  in_addr probe{};
  if (inet_pton(AF_INET, address.c_str(), &probe) != 1) {
    throw CameraError(where +
                      ": not an IPv4 address (camera.aravis.interface needs the camera's "
                      "address in camera.aravis.device)");
  }
  const std::string local = interface_ipv4_address(interface);
  if (local.empty()) {
    throw CameraError(where + ": the interface does not exist or holds no IPv4 address");
  }
  const std::unique_ptr<GInetAddress, GObjectUnref> local_address(
      g_inet_address_new_from_string(local.c_str()));
  const std::unique_ptr<GInetAddress, GObjectUnref> device_address(
      g_inet_address_new_from_string(address.c_str()));
  GError* error = nullptr;
  ArvDevice* device = arv_gv_device_new(local_address.get(), device_address.get(), &error);
  if (device == nullptr || error != nullptr) {
    if (device != nullptr) {
      g_object_unref(device);
    }
    throw CameraError(where + " (from " + local + "): " + take_message(error));
  }
  return device;
}

/// A GenICam string of @p camera (@p get: one of arv_camera_get_*_name); "?" if it has none.
std::string text(ArvCamera* camera, const char* (*get)(ArvCamera*, GError**)) {
  GError* error = nullptr;
  const char* value = get(camera, &error);
  if (error != nullptr) {
    g_error_free(error);
    return "?";
  }
  return value != nullptr ? value : "?";
}

}  // namespace

std::string interface_ipv4_address(const std::string& interface) {
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) {
    return {};
  }
  std::string address;
  for (const ifaddrs* a = list; a != nullptr; a = a->ifa_next) {
    if (a->ifa_addr != nullptr && a->ifa_addr->sa_family == AF_INET && interface == a->ifa_name) {
      char text[INET_ADDRSTRLEN] = {};
      inet_ntop(AF_INET, &reinterpret_cast<const sockaddr_in*>(a->ifa_addr)->sin_addr, text,
                sizeof(text));
      address = text;
      break;
    }
  }
  freeifaddrs(list);
  return address;
}

GigeIdentity identify_gige_camera(const std::string& address, const std::string& interface) {
  AravisCameraConfig config;
  config.device = address;
  config.interface = interface;
  const std::unique_ptr<ArvCamera, GObjectUnref> camera(gige::open_camera(config));
  // Aravis reads each from the SFNC feature or its older name (DeviceID for the serial).
  return GigeIdentity{
      text(camera.get(), arv_camera_get_vendor_name), text(camera.get(), arv_camera_get_model_name),
      text(camera.get(), arv_camera_get_device_serial_number), interface_ipv4_address(interface)};
}

namespace gige {

ArvCamera* open_camera(const AravisCameraConfig& config) {
  GError* error = nullptr;
  if (config.interface.empty()) {
    ArvCamera* camera =
        arv_camera_new(config.device.empty() ? nullptr : config.device.c_str(), &error);
    if (camera == nullptr || error != nullptr) {
      if (camera != nullptr) {
        g_object_unref(camera);
      }
      throw CameraError("camera '" + config.device + "': cannot open: " + take_message(error));
    }
    return camera;
  }
  ArvDevice* device = open_device_on(config.device, config.interface);
  // The camera takes its own reference to the device.
  ArvCamera* camera = arv_camera_new_with_device(device, &error);
  g_object_unref(device);
  if (camera == nullptr || error != nullptr) {
    if (camera != nullptr) {
      g_object_unref(camera);
    }
    throw CameraError("camera '" + config.device + "' on " + config.interface +
                      ": cannot open: " + take_message(error));
  }
  return camera;
}

}  // namespace gige
}  // namespace linetrack::drivers
