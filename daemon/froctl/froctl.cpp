#include "daemon/froctl/froctl.h"

#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <sstream>

#include "daemon/server.h"

namespace fro::froctl {

namespace {

std::string& socket_storage() {
  static std::string path;
  return path;
}
std::string& tcp_storage() {
  static std::string host_port;
  return host_port;
}
std::string& token_storage() {
  static std::string token;
  return token;
}

std::atomic<bool> g_interrupted{false};
void on_sigint(int) { g_interrupted.store(true); }

}  // namespace

void set_socket_path(std::string path) { socket_storage() = std::move(path); }
void set_tcp(std::string host_port, std::string token) {
  tcp_storage() = std::move(host_port);
  token_storage() = std::move(token);
}

const std::string& socket_path() {
  std::string& p = socket_storage();
  if (p.empty()) {
    const char* env = std::getenv("FROD_SOCKET");
    p = env && *env ? env : daemon::default_socket_path();
  }
  return p;
}

Result<std::unique_ptr<daemon::Client>> connect() {
  if (!tcp_storage().empty()) {
    const std::string& hp = tcp_storage();
    const size_t colon = hp.rfind(':');
    if (colon == std::string::npos) return InvalidArgument("--tcp: expected HOST:PORT, got '" + hp + "'");
    std::string token = token_storage();
    if (token.empty())
      if (const char* env = std::getenv("FROD_TOKEN")) token = env;
    char* end = nullptr;
    const long port = std::strtol(hp.c_str() + colon + 1, &end, 10);
    if (*end != '\0' || port <= 0 || port > 65535) return InvalidArgument("--tcp: bad port in '" + hp + "'");
    return daemon::Client::connect_tcp(hp.substr(0, colon), static_cast<int>(port), token);
  }
  return daemon::Client::connect_unix(socket_path());
}

Result<nlohmann::json> request(const nlohmann::json& body, std::chrono::milliseconds timeout) {
  FRO_ASSIGN_OR_RETURN(std::unique_ptr<daemon::Client> client, connect());
  return client->call(body, timeout);
}

std::string progress_bar(double fraction, const std::string& message, int width) {
  if (!std::isfinite(fraction)) fraction = 0;
  fraction = fraction < 0 ? 0 : fraction > 1 ? 1 : fraction;
  const int filled = static_cast<int>(std::lround(fraction * width));
  std::string bar = "[" + std::string(static_cast<size_t>(filled), '#') + std::string(static_cast<size_t>(width - filled), '.') + "]";
  char pct[16];
  std::snprintf(pct, sizeof pct, " %3d%%  ", static_cast<int>(std::lround(fraction * 100)));
  return bar + pct + message;
}

Result<nlohmann::json> run_job(const cli::Context& ctx, const nlohmann::json& body, std::chrono::seconds timeout) {
  FRO_ASSIGN_OR_RETURN(std::unique_ptr<daemon::Client> client, connect());
  FRO_ASSIGN_OR_RETURN(nlohmann::json accepted, client->call(body, std::chrono::seconds(30)));
  if (accepted.value("class", "") != "ACCEPTED") return ProtocolError("expected ACCEPTED, got " + accepted.dump());
  const uint64_t job = accepted["job"].get<uint64_t>();
  const bool bar = !ctx.json && ::isatty(STDERR_FILENO);
  struct sigaction sa {}, old {};
  sa.sa_handler = on_sigint;
  ::sigaction(SIGINT, &sa, &old);
  bool cancel_sent = false;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  Result<nlohmann::json> outcome = InternalError("no DONE");
  for (;;) {
    if (g_interrupted.load() && !cancel_sent) {
      cancel_sent = true;
      (void)client->send({{"cmd", "cancel"}, {"job", job}});
      if (bar) std::cerr << "\ncancelling...\n";
    }
    if (std::chrono::steady_clock::now() > deadline) {
      outcome = Timeout("job " + std::to_string(job) + " did not finish within " + std::to_string(timeout.count()) + " s");
      break;
    }
    Result<nlohmann::json> m = client->read(std::chrono::milliseconds(200));
    if (!m.ok()) {
      if (m.status().code() == ErrorCode::kTimeout) continue;
      outcome = m.status();
      break;
    }
    const std::string cls = (*m).value("class", "");
    if (cls == "PROGRESS" && (*m).value("job", uint64_t{0}) == job) {
      if (bar) std::cerr << "\r\033[K" << progress_bar((*m)["fraction"].get<double>(), (*m).value("message", "")) << std::flush;
    } else if (cls == "DONE" && (*m).value("job", uint64_t{0}) == job) {
      if (bar) std::cerr << "\r\033[K" << std::flush;
      if ((*m)["ok"].get<bool>()) outcome = (*m)["result"];
      else outcome = daemon::status_from_error_reply((*m)["error"]);
      break;
    }
  }
  ::sigaction(SIGINT, &old, nullptr);
  return outcome;
}

std::string human_lines(const nlohmann::json& j, int indent) {
  std::ostringstream os;
  const std::string pad(static_cast<size_t>(indent), ' ');
  if (!j.is_object()) {
    os << pad << j.dump() << "\n";
    return os.str();
  }
  for (auto it = j.begin(); it != j.end(); ++it) {
    if (it.key() == "class" || it.key() == "id") continue;
    const auto& v = it.value();
    if (v.is_object() && !v.empty()) {
      os << pad << it.key() << ":\n" << human_lines(v, indent + 2);
    } else if (v.is_string()) {
      os << pad << it.key() << ": " << v.get<std::string>() << "\n";
    } else if (v.is_array() && v.size() > 8) {
      os << pad << it.key() << ": [" << v.size() << " values]\n";
    } else {
      os << pad << it.key() << ": " << v.dump() << "\n";
    }
  }
  return os.str();
}

}  // namespace fro::froctl
