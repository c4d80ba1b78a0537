#include "daemon/client.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "core/json_fields.h"

namespace fro::daemon {

namespace {

using Clock = std::chrono::steady_clock;

ErrorCode code_from_name(const std::string& name) {
  for (int c = static_cast<int>(ErrorCode::kInvalidArgument); c <= static_cast<int>(ErrorCode::kInternal); ++c) {
    if (error_code_name(static_cast<ErrorCode>(c)) == name) return static_cast<ErrorCode>(c);
  }
  return ErrorCode::kInternal;
}

}  // namespace

Status status_from_error_reply(const nlohmann::json& reply) {
  const std::string message = reply.contains("message") && reply["message"].is_string() ? reply["message"].get<std::string>()
                                                                                        : "the daemon gave an ERROR without a message";
  const std::string code = reply.contains("code") && reply["code"].is_string() ? reply["code"].get<std::string>() : "internal";
  return Status(code_from_name(code), message);
}

Result<std::unique_ptr<Client>> Client::connect_unix(const std::string& path, std::chrono::milliseconds timeout) {
  sockaddr_un addr{};
  if (path.size() >= sizeof addr.sun_path) return InvalidArgument("socket path '" + path + "' is too long");
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return ErrnoError("cannot create socket", path, errno);
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) < 0) {
    const int e = errno;
    ::close(fd);
    if (e == ENOENT || e == ECONNREFUSED)
      return Disconnected("no daemon at " + path + " (" + std::strerror(e) + "); is frod running?");
    return ErrnoError("cannot connect", path, e);
  }
  std::unique_ptr<Client> client(new Client(fd));
  FRO_ASSIGN_OR_RETURN(client->version_, client->read(timeout));
  if (client->version_.value("class", "") != "VERSION")
    return ProtocolError(path + ": expected a VERSION object on connect, got " + client->version_.dump());
  return client;
}

Result<std::unique_ptr<Client>> Client::connect_tcp(const std::string& host, int port, const std::string& token,
                                                    std::chrono::milliseconds timeout) {
  const std::string where = host + ":" + std::to_string(port);
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return ErrnoError("cannot create socket", where, errno);
  sockaddr_in in{};
  in.sin_family = AF_INET;
  in.sin_port = htons(static_cast<uint16_t>(port));
  if (::inet_pton(AF_INET, host.c_str(), &in.sin_addr) != 1) {
    ::close(fd);
    return InvalidArgument("host '" + host + "' is not an IPv4 address");
  }
  if (::connect(fd, reinterpret_cast<sockaddr*>(&in), sizeof in) < 0) {
    const int e = errno;
    ::close(fd);
    return ErrnoError("cannot connect", where, e);
  }
  std::unique_ptr<Client> client(new Client(fd));
  FRO_ASSIGN_OR_RETURN(client->version_, client->read(timeout));
  FRO_ASSIGN_OR_RETURN(nlohmann::json auth, client->call({{"cmd", "auth"}, {"token", token}}, timeout));
  (void)auth;
  return client;
}

Client::~Client() {
  if (fd_ >= 0) ::close(fd_);
}

Status Client::send(const nlohmann::json& request) { return send_raw(to_line(request)); }

Status Client::send_raw(std::string_view bytes) {
  while (!bytes.empty()) {
    const ssize_t n = ::send(fd_, bytes.data(), bytes.size(), MSG_NOSIGNAL);
    if (n < 0) {
      if (errno == EINTR) continue;
      return Disconnected(std::string("the daemon closed the connection (") + std::strerror(errno) + ")");
    }
    bytes.remove_prefix(static_cast<size_t>(n));
  }
  return Status::Ok();
}

Result<nlohmann::json> Client::read(std::chrono::milliseconds timeout) {
  const auto deadline = Clock::now() + timeout;
  // The socket is looked at at least once, whatever the timeout: a short one (the interactive
  // calibration polls with 1 ms) used to run out before the first poll and never read anything.
  bool polled = false;
  for (;;) {
    if (const size_t nl = buffer_.find('\n'); nl != std::string::npos) {
      const std::string line = buffer_.substr(0, nl);
      buffer_.erase(0, nl + 1);
      FRO_ASSIGN_OR_RETURN(nlohmann::json message, parse_json(line, "daemon message"));
      if (!message.is_object() || !message.contains("class"))
        return ProtocolError("the daemon sent a message without a class: " + line.substr(0, 200));
      return message;
    }
    const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now()).count();
    if (left <= 0 && polled) return Timeout("no message from the daemon within " + std::to_string(timeout.count()) + " ms");
    polled = true;
    pollfd p{fd_, POLLIN, 0};
    const int r = ::poll(&p, 1, static_cast<int>(std::max<int64_t>(left, 0)));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) continue;
    char buf[16384];
    const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return Disconnected("the daemon closed the connection");
    buffer_.append(buf, static_cast<size_t>(n));
  }
}

Result<nlohmann::json> Client::call(nlohmann::json request, std::chrono::milliseconds timeout, const EventHandler& on_event) {
  const int64_t id = next_id_++;
  request["id"] = id;
  FRO_RETURN_IF_ERROR(send(request));
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    if (left.count() <= 0) return Timeout("no reply to '" + request.value("cmd", "") + "' within " + std::to_string(timeout.count()) + " ms");
    FRO_ASSIGN_OR_RETURN(nlohmann::json message, read(left));
    if (message.contains("id") && message["id"] == id) {
      if (message["class"] == "ERROR") return status_from_error_reply(message);
      return message;
    }
    if (message["class"] == "ERROR" && !message.contains("id")) return status_from_error_reply(message);
    if (on_event) on_event(message);
  }
}

}  // namespace fro::daemon
