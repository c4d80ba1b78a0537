// libFuzzer target for the scene parser (solver/scene.h): scene JSON and the PNG decoding behind it.
// Byte 0 picks the path: even -> the rest is scene JSON (image paths resolve in fuzz/corpus/scene/,
// where the seeds keep one small PNG); odd -> the rest is PNG bytes for decode_png_linear.
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/json_fields.h"
#include "solver/scene.h"

#ifndef FRO_SCENE_FUZZ_DIR
#define FRO_SCENE_FUZZ_DIR "fuzz/corpus/scene"
#endif

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const std::string rest(reinterpret_cast<const char*>(data) + 1, size - 1);
  if ((data[0] & 1) == 0) {
    auto j = fro::parse_json(rest, "fuzz");
    if (!j.ok()) return 0;
    auto scene = fro::solver::parse_scene(*j, FRO_SCENE_FUZZ_DIR, "fuzz");
    if (scene.ok()) {
      // Whatever parses must also validate and report sane channel counts.
      if (!fro::solver::validate(*scene).ok()) __builtin_trap();
      const int c = scene->channels();
      if (c != 1 && c != 3) __builtin_trap();
    }
  } else {
    auto img = fro::solver::decode_png_linear(rest, "fuzz", (data[0] & 2) != 0);
    if (img.ok() && img->color.empty()) __builtin_trap();
  }
  return 0;
}
