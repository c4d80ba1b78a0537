#include "daemon/server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <vector>

#include "core/log.h"

namespace fro::daemon {

namespace {

using Clock = std::chrono::steady_clock;

bool constant_time_equal(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

// True when something answers on the Unix socket at `path` (another frod is running).
bool unix_socket_is_live(const std::string& path) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return false;
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
  const bool live = ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0;
  ::close(fd);
  return live;
}

}  // namespace

struct Server::Client {
  int fd = -1;
  Session session;
  LineFramer framer;
  std::string out;  // unsent bytes
  size_t out_sent = 0;
  Clock::time_point partial_since{};
  bool partial_timing = false;
  bool closing = false;  // close once `out` is flushed
  uint64_t events_dropped = 0;
  explicit Client(size_t max_request) : framer(max_request) {}
  size_t pending() const { return out.size() - out_sent; }
};

Status validate(const ServerOptions& o) {
  if (o.socket_path.empty()) return InvalidArgument("server.socket_path: must not be empty");
  if (o.socket_path.size() >= sizeof(sockaddr_un::sun_path))
    return InvalidArgument("server.socket_path: '" + o.socket_path + "' is longer than " +
                           std::to_string(sizeof(sockaddr_un::sun_path) - 1) + " bytes");
  if (o.max_request_bytes < 64) return InvalidArgument("server.max_request_bytes: must be >= 64");
  if (o.partial_request_timeout.count() <= 0) return InvalidArgument("server.partial_request_timeout: must be > 0");
  if (o.max_clients < 1) return InvalidArgument("server.max_clients: must be >= 1");
  if (o.disconnect_output_bytes < o.max_pending_output_bytes)
    return InvalidArgument("server.disconnect_output_bytes: must be >= max_pending_output_bytes");
  if (o.tcp) {
    in_addr a{};
    if (::inet_pton(AF_INET, o.tcp->host.c_str(), &a) != 1 || (ntohl(a.s_addr) >> 24) != 127)
      return InvalidArgument("network.listen: host '" + o.tcp->host + "' is not an IPv4 loopback address (127.x.x.x)");
    if (o.tcp->port < 0 || o.tcp->port > 65535) return InvalidArgument("network.listen: port must be in [0, 65535]");
    if (o.tcp->token.size() < 16) return InvalidArgument("network.token: must be at least 16 characters");
  }
  return Status::Ok();
}

std::string default_socket_path() {
  if (const char* xdg = std::getenv("XDG_RUNTIME_DIR"); xdg && *xdg) return std::string(xdg) + "/frod.sock";
  const std::string run_user = "/run/user/" + std::to_string(::getuid());
  std::error_code ec;
  if (std::filesystem::is_directory(run_user, ec)) return run_user + "/frod.sock";
  return "/tmp/frod-" + std::to_string(::getuid()) + ".sock";
}

Server::Server(ServerOptions options, Handler handler) : options_(std::move(options)), handler_(std::move(handler)) {}

Server::~Server() {
  for (auto& [id, c] : clients_) ::close(c->fd);
  if (unix_fd_ >= 0) {
    ::close(unix_fd_);
    ::unlink(options_.socket_path.c_str());
  }
  if (tcp_fd_ >= 0) ::close(tcp_fd_);
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

Result<std::unique_ptr<Server>> Server::create(ServerOptions options, Handler handler) {
  if (options.socket_path.empty()) options.socket_path = default_socket_path();
  FRO_RETURN_IF_ERROR(validate(options));
  std::unique_ptr<Server> server(new Server(std::move(options), std::move(handler)));
  FRO_RETURN_IF_ERROR(server->bind_sockets());
  return server;
}

Status Server::bind_sockets() {
  wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (wake_fd_ < 0) return ErrnoError("cannot create", "eventfd", errno);

  const std::string& path = options_.socket_path;
  if (std::filesystem::exists(std::filesystem::symlink_status(path))) {
    if (unix_socket_is_live(path)) return FailedPrecondition("socket " + path + ": another daemon is listening there");
    ::unlink(path.c_str());  // stale, from a daemon that did not exit cleanly
  }
  unix_fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (unix_fd_ < 0) return ErrnoError("cannot create socket", path, errno);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
  // Bind under a umask that already gives 0660, so there is no moment with wider permissions.
  const mode_t old_mask = ::umask(0117);
  const int bound = ::bind(unix_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr);
  const int bind_errno = errno;
  ::umask(old_mask);
  if (bound < 0) return ErrnoError("cannot bind", path, bind_errno);
  if (::chmod(path.c_str(), 0660) < 0) return ErrnoError("cannot chmod 0660", path, errno);
  if (::listen(unix_fd_, 64) < 0) return ErrnoError("cannot listen", path, errno);

  if (options_.tcp) {
    const TcpListenOptions& t = *options_.tcp;
    const std::string where = t.host + ":" + std::to_string(t.port);
    tcp_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (tcp_fd_ < 0) return ErrnoError("cannot create socket", where, errno);
    const int one = 1;
    ::setsockopt(tcp_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    sockaddr_in in{};
    in.sin_family = AF_INET;
    in.sin_port = htons(static_cast<uint16_t>(t.port));
    ::inet_pton(AF_INET, t.host.c_str(), &in.sin_addr);
    if (::bind(tcp_fd_, reinterpret_cast<sockaddr*>(&in), sizeof in) < 0) return ErrnoError("cannot bind", where, errno);
    if (::listen(tcp_fd_, 64) < 0) return ErrnoError("cannot listen", where, errno);
    socklen_t len = sizeof in;
    ::getsockname(tcp_fd_, reinterpret_cast<sockaddr*>(&in), &len);
    tcp_port_ = ntohs(in.sin_port);
  }
  return Status::Ok();
}

void Server::request_stop() {
  stop_.store(true);
  const uint64_t one = 1;
  [[maybe_unused]] ssize_t n = ::write(wake_fd_, &one, sizeof one);
}

void Server::publish(const std::string& topic, nlohmann::json event, std::optional<ClientId> target) {
  {
    std::lock_guard lock(events_mutex_);
    if (events_.size() >= options_.max_queued_events) {
      events_.pop_front();
      ++events_overflowed_;
    }
    events_.push_back({topic, std::move(event), target});
  }
  const uint64_t one = 1;
  [[maybe_unused]] ssize_t n = ::write(wake_fd_, &one, sizeof one);
}

ServerStats Server::stats() const {
  std::lock_guard lock(stats_mutex_);
  return stats_;
}

Status Server::run() {
  std::vector<pollfd> fds;
  std::vector<ClientId> ids;
  while (!stop_.load()) {
    fds.clear();
    ids.clear();
    fds.push_back({wake_fd_, POLLIN, 0});
    fds.push_back({unix_fd_, POLLIN, 0});
    fds.push_back({tcp_fd_, static_cast<short>(tcp_fd_ >= 0 ? POLLIN : 0), 0});
    auto deadline = Clock::time_point::max();
    for (auto& [id, c] : clients_) {
      short events = 0;
      // Back-pressure: a client with a full output buffer is not read until it drains.
      if (!c->closing && c->pending() < options_.max_pending_output_bytes) events |= POLLIN;
      if (c->pending() > 0) events |= POLLOUT;
      fds.push_back({c->fd, events, 0});
      ids.push_back(id);
      if (c->partial_timing) deadline = std::min(deadline, c->partial_since + options_.partial_request_timeout);
    }
    int timeout_ms = 1000;
    if (deadline != Clock::time_point::max()) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now()).count();
      timeout_ms = static_cast<int>(std::clamp<long long>(left + 1, 0, 1000));
    }
    const int n = ::poll(fds.data(), fds.size(), timeout_ms);
    if (n < 0) {
      if (errno == EINTR) continue;
      return ErrnoError("poll failed", "control socket", errno);
    }
    if (fds[0].revents & POLLIN) {
      uint64_t count;
      [[maybe_unused]] ssize_t r = ::read(wake_fd_, &count, sizeof count);
    }
    drain_events();
    if (fds[1].revents & POLLIN) accept_clients(unix_fd_, false);
    if (fds[2].revents & POLLIN) accept_clients(tcp_fd_, true);
    for (size_t i = 0; i < ids.size(); ++i) {
      auto it = clients_.find(ids[i]);
      if (it == clients_.end()) continue;
      Client& c = *it->second;
      const short re = fds[3 + i].revents;
      if (re & (POLLIN | POLLHUP | POLLERR)) read_client(c);
      if (clients_.count(ids[i]) && (re & POLLOUT)) write_client(c);
    }
    expire_partial_requests(Clock::now());
  }
  // Last replies (the BYE to a shutdown request) go out before the sockets close; best effort.
  drain_events();
  std::vector<ClientId> ids_left;
  for (auto& [id, c] : clients_) ids_left.push_back(id);
  for (ClientId id : ids_left)
    if (auto it = clients_.find(id); it != clients_.end()) write_client(*it->second);
  return Status::Ok();
}

void Server::accept_clients(int listen_fd, bool tcp) {
  for (;;) {
    const int fd = ::accept4(listen_fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) return;  // EAGAIN: none left; other errors: the peer gave up before we accepted
    if (clients_.size() >= options_.max_clients) {
      const std::string line = to_line(error_reply(ResourceExhausted(
          "too many clients (" + std::to_string(options_.max_clients) + "); try again later")));
      [[maybe_unused]] ssize_t n = ::send(fd, line.data(), line.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      ::close(fd);
      continue;
    }
    if (tcp) {
      const int one = 1;
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    }
    auto client = std::make_unique<Client>(options_.max_request_bytes);
    client->fd = fd;
    client->session.id = next_id_++;
    client->session.tcp = tcp;
    client->session.authenticated = !tcp;
    Client& c = *client;
    clients_.emplace(c.session.id, std::move(client));
    {
      std::lock_guard lock(stats_mutex_);
      ++stats_.clients_total;
      stats_.clients_now = clients_.size();
    }
    nlohmann::json version = version_object();
    if (tcp) version["auth"] = "token";
    send(c, version, false);
    write_client(c);
  }
}

void Server::read_client(Client& c) {
  const ClientId id = c.session.id;
  char buf[16384];
  for (;;) {
    const ssize_t n = ::recv(c.fd, buf, sizeof buf, 0);
    if (n > 0) {
      for (const auto& item : c.framer.feed(std::string_view(buf, static_cast<size_t>(n)))) {
        handle_line(c, item);
        if (!clients_.count(id)) return;
      }
      if (c.framer.pending_bytes() > 0 || c.framer.skipping()) {
        if (!c.partial_timing) {
          c.partial_timing = true;
          c.partial_since = Clock::now();
        }
      } else {
        c.partial_timing = false;
      }
      if (c.pending() >= options_.max_pending_output_bytes) return;  // back-pressure
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) return;
    if (n < 0 && errno == EINTR) continue;
    // The peer closed (or the connection broke). A request it left half-sent is answered, in
    // case the peer only shut down its writing side and still reads.
    if (n == 0 && (c.framer.pending_bytes() > 0 || c.framer.skipping())) {
      c.framer.discard_partial();
      send(c, error_reply(ProtocolError("incomplete request: the connection closed before its newline")), false);
      write_client(c);
    }
    close_client(id);
    return;
  }
}

void Server::handle_line(Client& c, const LineFramer::Item& item) {
  {
    std::lock_guard lock(stats_mutex_);
    ++stats_.requests;
  }
  if (item.oversized) {
    send(c, error_reply(ResourceExhausted("request of " + std::to_string(item.dropped_bytes) + " bytes exceeds the limit of " +
                                          std::to_string(options_.max_request_bytes) + " bytes; dropped")),
         false);
    return;
  }
  if (item.line.find_first_not_of(" \t") == std::string::npos) return;  // blank lines are keep-alives
  Result<Request> request = parse_request(item.line);
  if (!request.ok()) {
    send(c, error_reply(request.status()), false);
    return;
  }
  if (c.session.tcp && !c.session.authenticated) {
    if (request->cmd != "auth") {
      send(c, error_reply(FailedPrecondition("not authenticated: send {\"cmd\":\"auth\",\"token\":...} first"), request->id), false);
      return;
    }
    auto token = request->body.find("token");
    if (token == request->body.end() || !token->is_string() ||
        !constant_time_equal(token->get<std::string>(), options_.tcp->token)) {
      send(c, error_reply(FailedPrecondition("auth: wrong token; closing"), request->id), false);
      c.closing = true;
      return;
    }
    c.session.authenticated = true;
    nlohmann::json ok = {{"class", "AUTH"}, {"authenticated", true}};
    if (!request->id.is_null()) ok["id"] = request->id;
    send(c, ok, false);
    return;
  }
  nlohmann::json reply;
  try {
    reply = handler_(c.session, *request);
  } catch (const std::exception& e) {
    // A handler must not throw; if a third-party call inside it did, the client still gets an answer.
    reply = error_reply(InternalError(std::string("request '") + request->cmd + "' failed: " + e.what()));
  }
  if (!reply.is_object() || !reply.contains("class")) reply = error_reply(InternalError("handler gave a reply without a class"));
  if (!request->id.is_null() && !reply.contains("id")) reply["id"] = request->id;
  send(c, reply, false);
}

void Server::send(Client& c, const nlohmann::json& message, bool is_event) {
  if (c.closing) return;
  if (is_event && c.pending() >= options_.max_pending_output_bytes) {
    ++c.events_dropped;
    std::lock_guard lock(stats_mutex_);
    ++stats_.events_dropped;
    return;
  }
  if (c.out_sent > 0 && c.out_sent == c.out.size()) {
    c.out.clear();
    c.out_sent = 0;
  }
  c.out += to_line(message);
  std::lock_guard lock(stats_mutex_);
  if (is_event) ++stats_.events_sent;
  if (message.value("class", "") == "ERROR") ++stats_.errors_sent;
}

void Server::write_client(Client& c) {
  const ClientId id = c.session.id;
  while (c.pending() > 0) {
    const ssize_t n = ::send(c.fd, c.out.data() + c.out_sent, c.pending(), MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n > 0) {
      c.out_sent += static_cast<size_t>(n);
      continue;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
    if (n < 0 && errno == EINTR) continue;
    close_client(id);  // EPIPE, ECONNRESET: the client vanished
    return;
  }
  if (c.pending() == 0) {
    c.out.clear();
    c.out_sent = 0;
    if (c.closing) close_client(id);
    return;
  }
  if (c.pending() > options_.disconnect_output_bytes) {
    log::warn("frod: client " + std::to_string(id) + " is not reading its replies; disconnecting");
    {
      std::lock_guard lock(stats_mutex_);
      ++stats_.clients_dropped;
    }
    close_client(id);
  }
}

void Server::drain_events() {
  std::deque<QueuedEvent> batch;
  uint64_t overflowed = 0;
  {
    std::lock_guard lock(events_mutex_);
    batch.swap(events_);
    overflowed = events_overflowed_;
    events_overflowed_ = 0;
  }
  if (overflowed) {
    std::lock_guard lock(stats_mutex_);
    stats_.events_dropped += overflowed;
  }
  for (auto& e : batch) {
    std::vector<ClientId> ids;
    for (auto& [id, c] : clients_) {
      if ((e.target && *e.target == id) || (c->session.authenticated && c->session.topics.count(e.topic))) ids.push_back(id);
    }
    for (ClientId id : ids) {
      auto it = clients_.find(id);
      if (it == clients_.end()) continue;
      send(*it->second, e.event, true);
    }
  }
  std::vector<ClientId> all;
  for (auto& [id, c] : clients_) all.push_back(id);
  for (ClientId id : all) {
    auto it = clients_.find(id);
    if (it != clients_.end() && it->second->pending() > 0) write_client(*it->second);
  }
}

void Server::expire_partial_requests(Clock::time_point now) {
  std::vector<ClientId> ids;
  for (auto& [id, c] : clients_) {
    if (c->partial_timing && now - c->partial_since >= options_.partial_request_timeout) ids.push_back(id);
  }
  for (ClientId id : ids) {
    Client& c = *clients_.at(id);
    c.framer.discard_partial();
    c.partial_timing = false;
    {
      std::lock_guard lock(stats_mutex_);
      ++stats_.requests;
    }
    send(c, error_reply(ProtocolError("incomplete request: no newline within " +
                                      std::to_string(options_.partial_request_timeout.count()) + " ms; dropped")),
         false);
    write_client(c);
  }
}

void Server::close_client(ClientId id) {
  auto it = clients_.find(id);
  if (it == clients_.end()) return;
  ::close(it->second->fd);
  clients_.erase(it);
  std::lock_guard lock(stats_mutex_);
  stats_.clients_now = clients_.size();
}

}  // namespace fro::daemon
