#include "camera_rig.hpp"

namespace linetrack::firmware {

std::unique_ptr<CameraRig> make_camera_rig(const AppConfig& c, drivers::sim::SimCell& cell) {
  if (c.camera.kind == CameraKind::kSim) {
    return nullptr;
  }
  auto cams = std::make_unique<CameraRig>();
  if (c.camera.kind == CameraKind::kAravis) {
    if (c.camera.serve_gige) {
      cams->server = std::make_unique<drivers::sim::GigeSimCamera>(cell, c.camera.gige);
    }
    cams->aravis = std::make_unique<drivers::AravisCamera>(c.camera.aravis);
    cams->loop = cams->aravis.get();
  } else {
    // The capture side first: what the loop's camera cannot do is the error that matters.
    cams->v4l2 = std::make_unique<drivers::V4l2Camera>(c.camera.v4l2);
    cams->loop = cams->v4l2.get();
    if (c.camera.serve_v4l2) {
      cams->v4l2_output = std::make_unique<drivers::sim::V4l2SimOutput>(cell, c.camera.v4l2_output);
    }
  }
  if (c.camera.triggered) {
    cams->tied = std::make_unique<drivers::PulseTiedCamera>(
        *cams->loop,
        drivers::PulseTieConfig{c.camera.aravis.max_stamp_error, c.camera.aravis.stamp_delay});
    cams->loop = cams->tied.get();
  }
  return cams;
}

}  // namespace linetrack::firmware
