#include "v4l2_util.hpp"

#include <cmath>
#include <limits>
#include <sstream>

#include "linetrack/drivers/camera/v4l2_camera.hpp"

namespace linetrack::drivers {

std::string fourcc_name(std::uint32_t f) {
  std::string s(4, ' ');
  for (std::size_t i = 0; i < 4; ++i) {
    const auto c = static_cast<char>((f >> (8U * i)) & 0xFFU);
    s[i] = c >= 32 && c < 127 ? c : '?';
  }
  return s;
}

namespace v4l2 {

std::string set_dv_timings(int fd, const std::string& where, bool output, int width, int height,
                           double fps) {
  std::uint32_t caps = 0;
  if (output) {
    v4l2_output o{};
    if (xioctl(fd, VIDIOC_G_OUTPUT, &o.index) == 0 && xioctl(fd, VIDIOC_ENUMOUTPUT, &o) == 0) {
      caps = o.capabilities;
    }
  } else {
    v4l2_input i{};
    int index = 0;
    if (xioctl(fd, VIDIOC_G_INPUT, &index) == 0) {
      i.index = static_cast<std::uint32_t>(index);
      if (xioctl(fd, VIDIOC_ENUMINPUT, &i) == 0) {
        caps = i.capabilities;
      }
    }
  }
  static_assert(V4L2_OUT_CAP_DV_TIMINGS == V4L2_IN_CAP_DV_TIMINGS, "one bit for both");
  if ((caps & V4L2_IN_CAP_DV_TIMINGS) == 0U) {
    return "";
  }
  v4l2_dv_timings best{};
  double best_err = std::numeric_limits<double>::infinity();
  std::ostringstream offered;
  int listed = 0;
  for (std::uint32_t k = 0;; ++k) {
    v4l2_enum_dv_timings e{};
    e.index = k;
    if (xioctl(fd, VIDIOC_ENUM_DV_TIMINGS, &e) != 0) {
      break;
    }
    const v4l2_bt_timings& bt = e.timings.bt;
    const double total = static_cast<double>(V4L2_DV_BT_FRAME_WIDTH(&bt)) *
                         static_cast<double>(V4L2_DV_BT_FRAME_HEIGHT(&bt));
    const double rate = total > 0.0 ? static_cast<double>(bt.pixelclock) / total : 0.0;
    if (bt.interlaced == 0U) {
      ++listed;
      if (listed <= 16) {
        offered << (listed > 1 ? ", " : "") << bt.width << "x" << bt.height << "p"
                << std::round(rate);
      }
    }
    if (bt.interlaced == 0U && static_cast<int>(bt.width) == width &&
        static_cast<int>(bt.height) == height && std::abs(rate - fps) < best_err) {
      best = e.timings;
      best_err = std::abs(rate - fps);
    }
  }
  if (!std::isfinite(best_err)) {
    throw CameraError(where + ": no progressive DV timings of " + std::to_string(width) + "x" +
                      std::to_string(height) + " (it offers " + offered.str() +
                      (listed > 16 ? ", ... " + std::to_string(listed) + " in all" : "") + ")");
  }
  if (xioctl(fd, VIDIOC_S_DV_TIMINGS, &best) != 0) {
    throw CameraError(where + ": setting DV timings " + std::to_string(width) + "x" +
                      std::to_string(height) + ": " + errno_text());
  }
  const v4l2_bt_timings& bt = best.bt;
  const double rate =
      static_cast<double>(bt.pixelclock) / (static_cast<double>(V4L2_DV_BT_FRAME_WIDTH(&bt)) *
                                            static_cast<double>(V4L2_DV_BT_FRAME_HEIGHT(&bt)));
  std::ostringstream d;
  d << "DV timings " << bt.width << "x" << bt.height << "p" << rate;
  return d.str();
}

std::string offered_formats(int fd, v4l2_buf_type type) {
  std::ostringstream os;
  for (std::uint32_t k = 0;; ++k) {
    v4l2_fmtdesc f{};
    f.index = k;
    f.type = type;
    if (xioctl(fd, VIDIOC_ENUM_FMT, &f) != 0) {
      break;
    }
    os << (k > 0 ? ", " : "") << fourcc_name(f.pixelformat);
    std::ostringstream sizes;
    for (std::uint32_t n = 0; n < 8; ++n) {
      v4l2_frmsizeenum fs{};
      fs.index = n;
      fs.pixel_format = f.pixelformat;
      if (xioctl(fd, VIDIOC_ENUM_FRAMESIZES, &fs) != 0) {
        break;
      }
      if (n > 0) {
        sizes << " ";
      }
      if (fs.type == V4L2_FRMSIZE_TYPE_DISCRETE) {
        sizes << fs.discrete.width << "x" << fs.discrete.height;
      } else {
        sizes << fs.stepwise.min_width << "x" << fs.stepwise.min_height << ".."
              << fs.stepwise.max_width << "x" << fs.stepwise.max_height;
        break;
      }
    }
    if (!sizes.str().empty()) {
      os << " (" << sizes.str() << ")";
    }
  }
  return os.str();
}

std::vector<MappedBuffer> map_buffers(int fd, const std::string& device, v4l2_buf_type type,
                                      std::size_t count) {
  v4l2_requestbuffers req{};
  req.count = static_cast<std::uint32_t>(count);
  req.type = type;
  req.memory = V4L2_MEMORY_MMAP;
  if (xioctl(fd, VIDIOC_REQBUFS, &req) != 0) {
    throw CameraError("V4L2 device '" + device + "': mmap streaming (REQBUFS): " + errno_text());
  }
  if (req.count < 2) {
    throw CameraError("V4L2 device '" + device + "': only " + std::to_string(req.count) +
                      " buffer(s) granted, 2 needed");
  }
  std::vector<MappedBuffer> out;
  for (std::uint32_t i = 0; i < req.count; ++i) {
    v4l2_buffer b{};
    b.type = type;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = i;
    if (xioctl(fd, VIDIOC_QUERYBUF, &b) != 0) {
      unmap_buffers(out);
      throw CameraError("V4L2 device '" + device + "': QUERYBUF " + std::to_string(i) + ": " +
                        errno_text());
    }
    void* p = mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd, b.m.offset);
    if (p == MAP_FAILED) {
      unmap_buffers(out);
      throw CameraError("V4L2 device '" + device + "': mmap of buffer " + std::to_string(i) + ": " +
                        errno_text());
    }
    out.push_back({p, b.length});
  }
  return out;
}

void unmap_buffers(std::vector<MappedBuffer>& buffers) noexcept {
  for (MappedBuffer& b : buffers) {
    if (b.data != nullptr) {
      munmap(b.data, b.length);
    }
  }
  buffers.clear();
}

}  // namespace v4l2
}  // namespace linetrack::drivers
