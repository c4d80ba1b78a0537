// libFuzzer target: the control protocol's parsers, as frod runs them on bytes from a client — the
// line framer (with a small limit, so oversized lines are exercised), the request envelope, and
// every command's strict field reader. Nothing may crash, hang or throw.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "daemon/protocol.h"
#include "daemon/requests.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace fro::daemon;
  LineFramer framer(4096);
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  // Feed in two pieces, split where the first byte says, as a socket would deliver them.
  const size_t split = size ? data[0] % (size + 1) : 0;
  std::vector<LineFramer::Item> items = framer.feed(bytes.substr(0, split));
  for (auto& item : framer.feed(bytes.substr(split))) items.push_back(std::move(item));
  for (const auto& item : items) {
    if (item.oversized) continue;
    fro::Result<Request> request = parse_request(item.line);
    if (!request.ok()) {
      (void)to_line(error_reply(request.status()));
      continue;
    }
    (void)parse_no_fields(*request);
    (void)parse_load_scene(*request);
    (void)parse_solve(*request);
    (void)parse_show(*request);
    (void)parse_stream_start(*request);
    (void)parse_calibrate_axis(*request);
    (void)parse_axis_key(*request);
    (void)parse_calibrate_color(*request);
    (void)parse_sweep(*request);
    (void)parse_stage(*request);
    (void)parse_subscribe(*request);
    (void)parse_cancel(*request);
    (void)parse_sim_fault(*request);
    (void)to_line(error_reply(fro::InvalidArgument("x"), request->id));
  }
  return 0;
}
