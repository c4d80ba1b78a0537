// A blocking client of the control protocol, for froctl and the tests: connect, read the VERSION
// object, send requests, read replies and events with a deadline.
#pragma once

#include <chrono>
#include <functional>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "daemon/protocol.h"

namespace fro::daemon {

class Client {
 public:
  // Connects to the Unix socket at `path` and reads the VERSION object.
  static Result<std::unique_ptr<Client>> connect_unix(const std::string& path,
                                                      std::chrono::milliseconds timeout = std::chrono::milliseconds(3000));
  // Connects to a loopback TCP listener, reads VERSION and authenticates with `token`.
  static Result<std::unique_ptr<Client>> connect_tcp(const std::string& host, int port, const std::string& token,
                                                     std::chrono::milliseconds timeout = std::chrono::milliseconds(3000));
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  const nlohmann::json& version() const { return version_; }

  Status send(const nlohmann::json& request);
  // Sends raw bytes as they are (tests: malformed and half-sent requests).
  Status send_raw(std::string_view bytes);
  // The next message, whatever its class. Timeout status when none comes in time.
  Result<nlohmann::json> read(std::chrono::milliseconds timeout);

  // Sends `request` with a fresh id and returns the reply with that id. Events read meanwhile go
  // to `on_event` (when given) and are otherwise dropped. An ERROR reply becomes a Status whose
  // code is the reply's "code".
  using EventHandler = std::function<void(const nlohmann::json& event)>;
  Result<nlohmann::json> call(nlohmann::json request, std::chrono::milliseconds timeout, const EventHandler& on_event = {});

  int fd() const { return fd_; }

 private:
  explicit Client(int fd) : fd_(fd) {}
  int fd_ = -1;
  std::string buffer_;
  nlohmann::json version_;
  int64_t next_id_ = 1;
};

// Turns an ERROR reply back into the Status it reports (the code by its snake_case name).
Status status_from_error_reply(const nlohmann::json& reply);

}  // namespace fro::daemon
