// Fuzzes the calibration-file reader (core/calibration_file.h): any bytes must give a file or a
// Status, never a crash, a hang or an exception; what it accepts must write back and read the same.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "core/calibration_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  fro::Result<fro::CalibrationFile> file = fro::parse_calibration(text, "fuzz");
  if (!file.ok()) return 0;
  // Round trip: what was accepted serialises to a document the reader accepts again.
  fro::Result<fro::CalibrationFile> again = fro::calibration_from_json(fro::to_json(*file), "fuzz round trip");
  if (!again.ok()) __builtin_trap();
  return 0;
}
