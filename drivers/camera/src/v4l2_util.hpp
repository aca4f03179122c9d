#pragma once
// Shared by the V4L2 capture driver and the simulated cell's V4L2 output: ioctl with EINTR
// retry, fourcc names, DV timings chosen by size, mmap'ed buffers.
#include <linux/videodev2.h>
#include <sys/ioctl.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "linetrack/drivers/camera/aravis_camera.hpp"  // CameraError

namespace linetrack::drivers::v4l2 {

inline int xioctl(int fd, unsigned long request, void* arg) noexcept {
  int r = 0;
  do {
    r = ioctl(fd, request, arg);
  } while (r == -1 && errno == EINTR);
  return r;
}

inline std::string errno_text() { return std::strerror(errno); }

inline std::uint32_t fourcc_of(const std::string& s) {
  if (s.size() != 4) {
    return 0;
  }
  return v4l2_fourcc(s[0], s[1], s[2], s[3]);
}

/// If the device's current input (or output) takes DV timings, sets the progressive timings of
/// @p width x @p height whose frame rate is nearest @p fps; returns a description ("" when the
/// device has none). @p output: an output device. Throws CameraError starting with @p where and
/// listing the sizes offered.
std::string set_dv_timings(int fd, const std::string& where, bool output, int width, int height,
                           double fps);

/// The formats (and their frame sizes, when listed) the device offers, for error messages.
std::string offered_formats(int fd, v4l2_buf_type type);

struct MappedBuffer {
  void* data = nullptr;
  std::size_t length = 0;
};
/// REQBUFS (mmap) of @p count buffers of @p type, each queried and mapped. Throws CameraError.
std::vector<MappedBuffer> map_buffers(int fd, const std::string& device, v4l2_buf_type type,
                                      std::size_t count);
void unmap_buffers(std::vector<MappedBuffer>& buffers) noexcept;

}  // namespace linetrack::drivers::v4l2
