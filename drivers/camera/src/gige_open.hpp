#pragma once
// How the Aravis driver opens its camera: by arv_camera_new (discovery) or, with an interface
// configured, directly on that interface's address (gige_open.cpp).
#include <arv.h>

#include "linetrack/drivers/camera/aravis_camera.hpp"

namespace linetrack::drivers::gige {

/// The camera of @p config, opened; the caller owns it (g_object_unref). Throws CameraError.
ArvCamera* open_camera(const AravisCameraConfig& config);

}  // namespace linetrack::drivers::gige
