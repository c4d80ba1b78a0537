// The control socket server: one I/O thread polls a Unix domain socket (and, only when the rig config
// asks for it, a loopback TCP socket that requires a token), frames JSON lines, hands each request
// to a handler and queues its reply, and fans events out to subscribed clients.
//
// Nothing a client does can stall or stop the daemon: oversized, malformed and half-sent requests get
// an ERROR reply; a client that stops reading has its events dropped (and counted) and, past a hard
// limit, is disconnected; a client that vanishes is forgotten.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "daemon/protocol.h"

namespace fro::daemon {

using ClientId = uint64_t;

struct TcpListenOptions {
  std::string host = "127.0.0.1";  // loopback only: anything else is refused
  int port = 0;                    // 0 picks a free port (tests)
  std::string token;               // required, at least 16 characters
};

struct ServerOptions {
  std::string socket_path;  // empty: default_socket_path()
  std::optional<TcpListenOptions> tcp;
  size_t max_request_bytes = kDefaultMaxRequestBytes;
  // A request whose line is not finished within this time is answered with an ERROR and dropped.
  std::chrono::milliseconds partial_request_timeout{2000};
  size_t max_clients = 256;
  // Events for a client with more than this much unsent output are dropped for that client.
  size_t max_pending_output_bytes = 1u << 20;
  // A client whose unsent output passes this is disconnected (it is not reading its replies).
  size_t disconnect_output_bytes = 8u << 20;
  // Events queued from other threads, at most; the oldest are dropped beyond it.
  size_t max_queued_events = 4096;
};
Status validate(const ServerOptions& options);

// $XDG_RUNTIME_DIR/frod.sock, else /run/user/<uid>/frod.sock when that folder exists, else
// /tmp/frod-<uid>.sock.
std::string default_socket_path();

// What the handler sees of the connection a request came on.
struct Session {
  ClientId id = 0;
  bool tcp = false;
  bool authenticated = false;  // Unix clients are authenticated by the socket's permissions
  std::set<std::string> topics;  // event topics this client subscribed to
};

struct ServerStats {
  uint64_t clients_now = 0;
  uint64_t clients_total = 0;
  uint64_t requests = 0;
  uint64_t errors_sent = 0;
  uint64_t events_sent = 0;
  uint64_t events_dropped = 0;  // per client, summed: slow readers and the cross-thread queue's cap
  uint64_t clients_dropped = 0;  // disconnected for not reading
};

class Server {
 public:
  // Returns the reply to a request (always an object with a "class"). Runs on the I/O thread, so it
  // must not block: long work goes to the controller's job thread.
  using Handler = std::function<nlohmann::json(Session& session, const Request& request)>;

  // Binds the sockets (0660; a stale socket file is replaced, a live one is an error).
  static Result<std::unique_ptr<Server>> create(ServerOptions options, Handler handler);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Serves until request_stop(). Returns Ok on a requested stop.
  Status run();
  // Async-signal-safe and thread safe: makes run() return soon.
  void request_stop();

  // Thread safe: queues `event` for every client subscribed to `topic`, and for `target` whether it
  // subscribed or not (a job's events reach the client that started it).
  void publish(const std::string& topic, nlohmann::json event, std::optional<ClientId> target = std::nullopt);

  ServerStats stats() const;
  const std::string& socket_path() const { return options_.socket_path; }
  int tcp_port() const { return tcp_port_; }  // 0 when there is no TCP listener

 private:
  struct Client;
  struct QueuedEvent {
    std::string topic;
    nlohmann::json event;
    std::optional<ClientId> target;
  };

  Server(ServerOptions options, Handler handler);
  Status bind_sockets();
  void accept_clients(int listen_fd, bool tcp);
  void read_client(Client& client);
  void write_client(Client& client);
  void handle_line(Client& client, const LineFramer::Item& item);
  void send(Client& client, const nlohmann::json& message, bool is_event);
  void drain_events();
  void expire_partial_requests(std::chrono::steady_clock::time_point now);
  void close_client(ClientId id);

  ServerOptions options_;
  Handler handler_;
  int unix_fd_ = -1, tcp_fd_ = -1, wake_fd_ = -1;
  int tcp_port_ = 0;
  std::atomic<bool> stop_{false};
  std::map<ClientId, std::unique_ptr<Client>> clients_;
  ClientId next_id_ = 1;

  mutable std::mutex events_mutex_;
  std::deque<QueuedEvent> events_;
  uint64_t events_overflowed_ = 0;

  mutable std::mutex stats_mutex_;
  ServerStats stats_;
};

}  // namespace fro::daemon
