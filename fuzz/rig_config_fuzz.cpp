// libFuzzer target: the rig config parser (rig/config.h) on arbitrary text. Bad configs must come
// back as errors naming the field; nothing may crash or throw. A config that parses must survive
// the round trip through to_json.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "core/json_fields.h"
#include "rig/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  fro::Result<nlohmann::json> json = fro::parse_json(text, "fuzz.json");
  if (!json.ok()) return 0;
  fro::Result<fro::rig::RigConfig> config = fro::rig::parse_rig_config(*json, "fuzz.json", "/tmp");
  if (!config.ok()) return 0;
  fro::Result<fro::rig::RigConfig> again = fro::rig::parse_rig_config(fro::rig::to_json(*config), "roundtrip", "/tmp");
  if (!again.ok()) std::abort();  // what the writer writes, the reader must read
  return 0;
}
