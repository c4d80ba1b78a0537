// froctl's shared pieces: the connection to frod, running a job to its DONE with a progress bar,
// and the human rendering of replies.
#pragma once

#include <chrono>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "daemon/client.h"
#include "tools/cli/command.h"

namespace fro::froctl {

// The socket: --socket before the subcommand, else $FROD_SOCKET, else the default path.
void set_socket_path(std::string path);
const std::string& socket_path();
// Set by --tcp HOST:PORT and --token (or $FROD_TOKEN): connect over loopback TCP instead.
void set_tcp(std::string host_port, std::string token);

Result<std::unique_ptr<daemon::Client>> connect();

// One request, one reply (an ERROR reply becomes its Status).
Result<nlohmann::json> request(const nlohmann::json& body, std::chrono::milliseconds timeout = std::chrono::seconds(30));

// Starts a job (the reply must be ACCEPTED), follows its PROGRESS events with a bar on stderr (not
// with --json, nor when stderr is no terminal), and returns its DONE event's result, or the job's
// error. Ctrl-C sends cancel and keeps waiting for the DONE.
Result<nlohmann::json> run_job(const cli::Context& ctx, const nlohmann::json& body,
                               std::chrono::seconds timeout = std::chrono::seconds(3600));

// A progress bar line: "[#########.........]  45%  angle 3 of 7".
std::string progress_bar(double fraction, const std::string& message, int width = 30);

// Human lines for a JSON object: "key: value" for scalars, nested objects indented.
std::string human_lines(const nlohmann::json& j, int indent = 0);

}  // namespace fro::froctl
