// The control protocol's wire format (docs/DAEMON.md): JSON lines. Every message is one JSON object
// on one line, ending in '\n'. Every message the daemon sends carries a "class" (gpsd style); a
// request carries a "cmd" and may carry an "id" that its reply echoes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"

namespace fro::daemon {

inline constexpr int kProtocolMajor = 1;
inline constexpr int kProtocolMinor = 0;
// A request line longer than this is refused (the daemon never buffers more per client).
inline constexpr size_t kDefaultMaxRequestBytes = 64 * 1024;

// Splits a byte stream into lines, refusing lines over `max_line_bytes` without buffering them:
// an oversized line is skipped up to its newline and reported once.
class LineFramer {
 public:
  struct Item {
    std::string line;       // without the '\n'; empty when `oversized`
    bool oversized = false;  // the line exceeded the limit and was dropped
    size_t dropped_bytes = 0;
  };

  explicit LineFramer(size_t max_line_bytes = kDefaultMaxRequestBytes) : max_(max_line_bytes) {}

  // Appends bytes and returns every line completed by them, in order.
  std::vector<Item> feed(std::string_view bytes);
  // Bytes of an unfinished line held now (0 while skipping an oversized one).
  size_t pending_bytes() const { return skipping_ ? 0 : partial_.size(); }
  bool skipping() const { return skipping_; }
  // Drops the unfinished line (a half-sent request that timed out, or the peer closed).
  void discard_partial();

 private:
  size_t max_;
  std::string partial_;
  bool skipping_ = false;
  size_t skipped_ = 0;
};

// A parsed request: the command name, the optional id to echo, and the whole object for the
// command's own strict field reading.
struct Request {
  std::string cmd;
  nlohmann::json id;  // null when absent
  nlohmann::json body;
};

// Parses one request line. Errors name what is wrong ("request: not valid JSON at byte 7",
// "request.cmd: missing (required)").
Result<Request> parse_request(std::string_view line);

// {"class":"ERROR","code":"invalid_argument","message":...} (+ "id" when the request had one).
nlohmann::json error_reply(const Status& status, const nlohmann::json& id = nullptr);
// The object sent on connect.
nlohmann::json version_object();

// One line on the wire: compact JSON plus '\n'. Invalid UTF-8 in strings is replaced, never thrown.
std::string to_line(const nlohmann::json& message);

}  // namespace fro::daemon
