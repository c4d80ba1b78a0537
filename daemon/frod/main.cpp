// frod [--config FILE] [--socket PATH] [--print-config] [--log-level LEVEL]: the rig's controller.
// It opens the rig the config describes (the simulated rig when no config is given), listens on
// its control socket (docs/DAEMON.md) and serves until SIGTERM, SIGINT or a "shutdown" request.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <string>

#include "core/log.h"
#include "core/process_stats.h"
#include "daemon/controller.h"
#include "daemon/rig_workbench.h"
#include "daemon/sd_notify.h"
#include "daemon/server.h"
#include "rig/config.h"

namespace {

fro::daemon::Server* g_server = nullptr;

void on_signal(int) {
  if (g_server) g_server->request_stop();  // async-signal-safe: an eventfd write
}

int usage_error(const std::string& message) {
  std::cerr << "frod: " << message << "\nusage: frod [--config FILE] [--socket PATH] [--print-config] [--log-level debug|info|warn|error]\n";
  return 2;
}

int fail(const fro::Status& status) {
  std::cerr << "frod: " << status.to_string() << std::endl;
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  fro::keep_freed_memory();  // a stream's per-frame buffers reused, not page-faulted anew
  std::string config_path, socket_path, level = "info";
  bool print_config = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](std::string* out) {
      if (i + 1 >= argc) return false;
      *out = argv[++i];
      return true;
    };
    if (a == "--config") {
      if (!value(&config_path)) return usage_error("--config needs a file");
    } else if (a == "--socket") {
      if (!value(&socket_path)) return usage_error("--socket needs a path");
    } else if (a == "--log-level") {
      if (!value(&level)) return usage_error("--log-level needs a level");
    } else if (a == "--print-config") {
      print_config = true;
    } else if (a == "--help" || a == "-h") {
      std::cout << "frod: the controller of the FRO two-layer display rig\n"
                   "  --config FILE      rig config (default: the embedded simulated rig)\n"
                   "  --socket PATH      control socket (default: " << fro::daemon::default_socket_path() << ")\n"
                   "  --print-config     print the effective rig config as JSON and exit\n"
                   "  --log-level LEVEL  debug | info | warn | error\n";
      return 0;
    } else {
      return usage_error("unknown argument '" + a + "'");
    }
  }
  if (level == "debug") fro::log::set_level(fro::log::Level::kDebug);
  else if (level == "info") fro::log::set_level(fro::log::Level::kInfo);
  else if (level == "warn") fro::log::set_level(fro::log::Level::kWarn);
  else if (level == "error") fro::log::set_level(fro::log::Level::kError);
  else return usage_error("--log-level must be debug, info, warn or error, got '" + level + "'");

  fro::Result<fro::rig::RigConfig> config = config_path.empty() ? fro::Result<fro::rig::RigConfig>(fro::rig::default_config())
                                                                : fro::rig::load_rig_config(config_path);
  if (!config.ok()) return fail(config.status());
  if (config_path.empty()) config->source = "(embedded default: the simulated rig)";
  if (print_config) {
    std::cout << fro::rig::to_json(*config).dump(2) << std::endl;
    return 0;
  }

  ::signal(SIGPIPE, SIG_IGN);
  fro::log::info("frod: opening rig '" + config->rig_id + "' from " + config->source);
  fro::Result<std::unique_ptr<fro::daemon::RigWorkbench>> bench = fro::daemon::RigWorkbench::create(*config);
  if (!bench.ok()) return fail(bench.status());

  fro::daemon::ServerOptions server_options;
  server_options.socket_path = socket_path;
  if (config->network) server_options.tcp = fro::daemon::TcpListenOptions{config->network->host, config->network->port, config->network->token};

  // The server and the controller refer to each other: events go out through the server, requests
  // come in to the controller. The controller is made first and given the server's publish.
  std::unique_ptr<fro::daemon::Server> server;
  std::atomic<fro::daemon::Server*> publish_to{nullptr};  // read by the controller's threads
  fro::daemon::Controller controller(
      std::move(*bench), [&publish_to](const std::string& topic, nlohmann::json event, std::optional<fro::daemon::ClientId> target) {
        if (fro::daemon::Server* s = publish_to.load()) s->publish(topic, std::move(event), target);
      });
  fro::Result<std::unique_ptr<fro::daemon::Server>> created = fro::daemon::Server::create(
      server_options, [&controller](fro::daemon::Session& s, const fro::daemon::Request& r) { return controller.handle(s, r); });
  if (!created.ok()) {
    controller.shutdown();
    return fail(created.status());
  }
  server = std::move(*created);
  g_server = server.get();
  publish_to.store(server.get());
  controller.set_shutdown_hook([&server] { server->request_stop(); });
  controller.set_server_stats([&server] {
    const fro::daemon::ServerStats s = server->stats();
    return nlohmann::json{{"clients", s.clients_now}, {"clients_total", s.clients_total}, {"requests", s.requests},
                          {"errors_sent", s.errors_sent}, {"events_sent", s.events_sent}, {"events_dropped", s.events_dropped}};
  });
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  ::sigemptyset(&sa.sa_mask);
  ::sigaction(SIGTERM, &sa, nullptr);
  ::sigaction(SIGINT, &sa, nullptr);

  std::string where = server->socket_path();
  if (server->tcp_port()) where += " and " + config->network->host + ":" + std::to_string(server->tcp_port()) + " (token)";
  fro::log::info("frod: serving on " + where);
  if (fro::Status s = fro::daemon::sd_notify_send("READY=1\nSTATUS=serving on " + where + "\n"); !s.ok())
    fro::log::warn("frod: sd_notify: " + s.to_string());

  fro::Status run = server->run();
  (void)fro::daemon::sd_notify_send("STOPPING=1\n");
  fro::log::info("frod: stopping (cancelling the running job, if any)");
  controller.shutdown();  // the job sees its cancel; a calibration writes nothing when cancelled
  publish_to.store(nullptr);
  g_server = nullptr;
  server.reset();
  if (!run.ok()) return fail(run);
  fro::log::info("frod: stopped cleanly");
  return 0;
}
