// The Aravis camera driver against Aravis' own GigE Vision fake camera on 127.0.0.1: real GVCP
// (control) and GVSP (stream) over loopback, in-process. Runs only in a private network
// namespace with loopback alone (ctest starts it under `unshare -n`); main() refuses otherwise,
// because GigE Vision discovery broadcasts on every interface.
#include "linetrack/drivers/camera/aravis_camera.hpp"

#include <arv.h>
#include <gtest/gtest.h>
#include <ifaddrs.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <thread>

namespace linetrack::drivers {
namespace {

using namespace std::chrono_literals;

constexpr int kWidth = 640;
constexpr int kHeight = 480;

std::chrono::nanoseconds mono_now() {
  timespec t{};
  clock_gettime(CLOCK_MONOTONIC, &t);
  return std::chrono::seconds(t.tv_sec) + std::chrono::nanoseconds(t.tv_nsec);
}

std::uint8_t pixel(std::uint32_t seq, int row, int col) {
  return static_cast<std::uint8_t>(
      (seq * 7U + static_cast<std::uint32_t>(row) * 3U + static_cast<std::uint32_t>(col)) & 0xFFU);
}

// Runs in the fake camera's thread: a sequence number in the first four bytes, then a pattern
// that depends on it, so that a frame can be checked pixel by pixel on arrival.
void fill(ArvBuffer* buffer, void* data, guint32, guint32, ArvPixelFormat) {
  auto* seq = static_cast<std::uint32_t*>(data);
  // The fake camera fills before it sets the received size: the image size is what counts.
  size_t size = 0;
  auto* p = static_cast<std::uint8_t*>(const_cast<void*>(arv_buffer_get_data(buffer, &size)));
  if (p == nullptr || arv_buffer_get_image_width(buffer) != kWidth ||
      arv_buffer_get_image_height(buffer) != kHeight) {
    return;
  }
  const std::uint32_t s = ++*seq;
  for (int r = 0; r < kHeight; ++r) {
    for (int c = 0; c < kWidth; ++c) {
      p[r * kWidth + c] = pixel(s, r, c);
    }
  }
  std::memcpy(p, &s, sizeof(s));
}

struct FakeCamera {
  explicit FakeCamera(double lost_ratio = 0.0) {
    gv = arv_gv_fake_camera_new("127.0.0.1", "LT0001");
    ArvFakeCamera* fc = arv_gv_fake_camera_get_fake_camera(gv);
    arv_fake_camera_set_fill_pattern(fc, fill, &seq);
    arv_fake_camera_set_trigger_frequency(fc, 1000.0);  // poll for triggers each ms
    if (lost_ratio > 0.0) {
      g_object_set(gv, "gvsp-lost-ratio", lost_ratio, nullptr);
    }
  }
  ~FakeCamera() { g_object_unref(gv); }
  ArvGvFakeCamera* gv = nullptr;
  std::uint32_t seq = 0;
};

AravisCameraConfig config() {
  AravisCameraConfig c;
  c.device = "127.0.0.1";
  c.width = kWidth;
  c.height = kHeight;
  c.trigger = "Software";
  c.exposure_s = 0.001;
  return c;
}

/// Polls the camera as the loop would (every 5 ms) until @p enough says so or kPatience has
/// passed; checks each frame's pixels. The tests wait for a count of frames, never for a rate:
/// how many of a second's triggers give a frame is the machine's load (under ASan with other
/// tests beside it 25 of 50 did not come), what each frame is is the driver's.
constexpr std::chrono::milliseconds kPatience{30000};
struct Collected {
  int frames = 0;
  int bad_pixels = 0;
  int out_of_order = 0;
  int before_trigger = 0;
};
template <typename Enough>
Collected collect(AravisCamera& cam, Enough enough) {
  Collected c;
  std::uint64_t last_id = 0;
  std::uint32_t last_seq = 0;
  const auto end = mono_now() + kPatience;
  while (mono_now() < end && !enough(c)) {
    FrameInfo info;
    if (cam.try_take_frame_rt(info) == DriverStatus::kOk) {
      ++c.frames;
      const auto row0 = cam.row_rt(0);
      std::uint32_t seq = 0;
      std::memcpy(&seq, row0.data(), sizeof(seq));
      for (int r : {1, 100, 239, 479}) {
        const auto row = cam.row_rt(r);
        for (int col = 0; col < kWidth; col += 7) {
          c.bad_pixels += row[static_cast<std::size_t>(col)] != pixel(seq, r, col) ? 1 : 0;
        }
      }
      // Ids are 16 bit and wrap: later means a step of 1..32767 modulo 2^16.
      const std::uint64_t step = (info.frame_id - last_id) & 0xFFFFU;
      c.out_of_order += (last_id != 0 && (step == 0 || step > 0x7FFFU)) || seq <= last_seq;
      c.before_trigger += info.host_stamp < info.trigger_stamp ? 1 : 0;
      last_id = info.frame_id;
      last_seq = seq;
    }
    std::this_thread::sleep_for(5ms);
  }
  return c;
}

TEST(AravisCamera, SoftwareTriggeredFramesCrossGvspPixelExactAndInOrder) {
  FakeCamera fake;
  AravisCamera cam(config());
  cam.start(mono_now() + 20ms, 20ms);
  const Collected c = collect(cam, [](const Collected& got) { return got.frames >= 50; });
  cam.stop();
  const CameraStats s = cam.stats();
  std::printf(
      "frames %d, stats: frames %llu incomplete %llu timeouts %llu dropped %llu late %llu; "
      "device offset %lld ns, spread %lld ns\n",
      c.frames, static_cast<unsigned long long>(s.frames),
      static_cast<unsigned long long>(s.incomplete), static_cast<unsigned long long>(s.timeouts),
      static_cast<unsigned long long>(s.dropped), static_cast<unsigned long long>(s.late),
      static_cast<long long>(cam.device_offset_ns()),
      static_cast<long long>(cam.device_offset_spread_ns()));
  EXPECT_GE(c.frames, 50);
  EXPECT_LE(s.frames, s.triggers);  // never a frame without its trigger
  EXPECT_EQ(c.bad_pixels, 0);
  EXPECT_EQ(c.out_of_order, 0);
  EXPECT_EQ(c.before_trigger, 0);  // each frame is stamped with a trigger fired before it came
  EXPECT_EQ(s.incomplete, 0U);
  EXPECT_EQ(s.repeated, 0U);
  // The device clock of the fake camera is CLOCK_REALTIME: its offset to CLOCK_MONOTONIC is the
  // clocks' difference (less a transfer delay).
  timespec rt{};
  timespec mt{};
  clock_gettime(CLOCK_REALTIME, &rt);
  clock_gettime(CLOCK_MONOTONIC, &mt);
  const long long clocks =
      (static_cast<long long>(mt.tv_sec) - rt.tv_sec) * 1000000000LL + (mt.tv_nsec - rt.tv_nsec);
  EXPECT_NEAR(static_cast<double>(cam.device_offset_ns()), static_cast<double>(clocks), 50e6);
}

TEST(AravisCamera, LostPacketsGiveDamagedFramesThatAreCountedNeverHandedOn) {
  FakeCamera fake(0.002);  // 0.2 % of the stream packets never sent (no resend by the fake)
  AravisCameraConfig c = config();
  c.frame_timeout = 100ms;
  AravisCamera cam(c);
  cam.start(mono_now() + 20ms, 20ms);
  // Until enough good frames and some damaged ones (0.2 % of ~220 packets a frame: about a
  // third damaged).
  const Collected got = collect(cam, [&cam](const Collected& g) {
    const CameraStats now = cam.stats();
    return g.frames > 10 && now.incomplete + now.timeouts + now.dropped > 0;
  });
  cam.stop();
  const CameraStats s = cam.stats();
  std::printf(
      "frames %d; incomplete %llu, timeouts %llu, dropped %llu, missing packets %llu, "
      "resent %llu\n",
      got.frames, static_cast<unsigned long long>(s.incomplete),
      static_cast<unsigned long long>(s.timeouts), static_cast<unsigned long long>(s.dropped),
      static_cast<unsigned long long>(s.missing_packets),
      static_cast<unsigned long long>(s.resent_packets));
  EXPECT_GT(got.frames, 10);  // survived: complete frames still come
  EXPECT_GT(s.incomplete + s.timeouts + s.dropped, 0U);
  // One outcome per trigger, no more (a dropped id may follow a timed-out one: a few over).
  EXPECT_LE(s.frames + s.incomplete + s.timeouts + s.dropped, s.triggers + 10U);
  EXPECT_EQ(got.bad_pixels, 0);  // no damaged frame reached the loop
  EXPECT_EQ(got.out_of_order, 0);
}

TEST(AravisCamera, OpenedOnItsInterfaceWithoutDiscoveryItsFramesStillCome) {
  FakeCamera fake;
  AravisCameraConfig c = config();
  c.interface = "lo";  // arv_gv_device_new from 127.0.0.1: unicast GVCP only
  AravisCamera cam(c);
  cam.start(mono_now() + 20ms, 20ms);
  const Collected got = collect(cam, [](const Collected& g) { return g.frames >= 25; });
  cam.stop();
  EXPECT_GE(got.frames, 25);
  EXPECT_EQ(got.bad_pixels, 0);
  EXPECT_EQ(got.out_of_order, 0);
}

TEST(AravisCamera, TheCameraIsIdentifiedOnItsInterfaceAndRefusedWhereItIsNot) {
  FakeCamera fake;
  const GigeIdentity id = identify_gige_camera("127.0.0.1", "lo");
  std::printf("identity: '%s' '%s' '%s' from %s\n", id.vendor.c_str(), id.model.c_str(),
              id.serial.c_str(), id.local_address.c_str());
  EXPECT_EQ(id.serial, "LT0001");  // the fake camera's serial, read over GVCP
  EXPECT_EQ(id.local_address, "127.0.0.1");
  EXPECT_EQ(interface_ipv4_address("lo"), "127.0.0.1");
  EXPECT_EQ(interface_ipv4_address("lt-none0"), "");
  // An interface this namespace does not have: refused by name, nothing sent.
  try {
    (void)identify_gige_camera("127.0.0.1", "lt-none0");
    FAIL() << "identified a camera on an interface that does not exist";
  } catch (const CameraError& e) {
    EXPECT_NE(std::string(e.what()).find("on lt-none0: the interface does not exist"),
              std::string::npos)
        << e.what();
  }
  // No camera at that address: no answer, said so.
  try {
    (void)identify_gige_camera("127.0.0.9", "lo");
    FAIL() << "a camera answered at 127.0.0.9";
  } catch (const CameraError& e) {
    EXPECT_NE(std::string(e.what()).find("camera '127.0.0.9' on lo"), std::string::npos)
        << e.what();
  }
}

TEST(AravisCamera, AnUnknownCameraIsRefusedByName) {
  AravisCameraConfig c = config();
  c.device = "LT-no-such-camera";
  try {
    AravisCamera cam(c);
    FAIL() << "opened a camera that does not exist";
  } catch (const CameraError& e) {
    EXPECT_NE(std::string(e.what()).find("camera 'LT-no-such-camera'"), std::string::npos)
        << e.what();
  }
}

TEST(AravisCamera, ATriggerSourceTheCameraLacksIsRefusedByName) {
  FakeCamera fake;
  AravisCameraConfig c = config();
  c.trigger = "Line7";
  try {
    AravisCamera cam(c);
    FAIL() << "accepted trigger source Line7";
  } catch (const CameraError& e) {
    EXPECT_NE(std::string(e.what()).find("trigger 'Line7'"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace linetrack::drivers

int main(int argc, char** argv) {
  // Refuse to run where discovery could reach a real network: loopback must be the only
  // interface (a private network namespace, `unshare -n` + `ip link set lo up`).
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) {
    std::perror("getifaddrs");
    return 1;
  }
  bool lo_up = false;
  for (ifaddrs* i = list; i != nullptr; i = i->ifa_next) {
    if (std::strcmp(i->ifa_name, "lo") != 0) {
      std::fprintf(stderr, "aravis tests: interface %s present: run inside `unshare -n`\n",
                   i->ifa_name);
      freeifaddrs(list);
      return 1;
    }
    lo_up = true;
  }
  freeifaddrs(list);
  if (!lo_up) {
    std::fprintf(stderr, "aravis tests: loopback is down (ip link set lo up)\n");
    return 1;
  }
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
