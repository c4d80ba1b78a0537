// GigE Vision and USB3 Vision cameras through Aravis 0.8. Aravis types stay in the .cpp.
//
// URI rest: a device id as Aravis lists it ("Fake_1", "Aravis-Fake-GV01"), or the camera's IP address
// ("127.0.0.1"), which is the reliable way to reach a GigE camera on a host with several interfaces.
// An empty rest opens the first camera found. Ids starting with "Fake" enable Aravis's in-process
// fake interface first.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "capture/camera.h"

namespace fro::capture {

Result<std::unique_ptr<Camera>> open_aravis_camera(const std::string& device);

// Steps from one GigE Vision block id to the next: 1 for the following frame, more across a gap,
// 0 for a repeat, negative for a late (out-of-order) buffer. GigE Vision 1.x ids are 16 bits, run
// 1..65535 and wrap skipping 0; larger ids (GigE Vision 2 and USB3 Vision) are 64-bit counters.
int64_t aravis_frame_id_step(uint64_t previous, uint64_t next);
// Frames lost between two ids: step - 1 for a forward step, else 0.
uint64_t aravis_frames_missed(uint64_t previous, uint64_t next);

}  // namespace fro::capture
