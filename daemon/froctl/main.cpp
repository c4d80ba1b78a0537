// froctl [--socket PATH | --tcp HOST:PORT [--token T]] <command> ...: the client of frod.
#include <cstring>
#include <string>
#include <vector>

#include "daemon/froctl/froctl.h"
#include "tools/cli/command.h"

int main(int argc, char** argv) {
  // The connection options come before the subcommand; CLI11 sees the rest.
  std::vector<char*> rest{argv[0]};
  std::string tcp, token;
  int i = 1;
  for (; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> std::string {
      const std::string prefix = std::string(name) + "=";
      if (a.rfind(prefix, 0) == 0) return a.substr(prefix.size());
      if (i + 1 >= argc) {
        std::fprintf(stderr, "froctl: %s needs a value\n", name);
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--socket" || a.rfind("--socket=", 0) == 0) fro::froctl::set_socket_path(value("--socket"));
    else if (a == "--tcp" || a.rfind("--tcp=", 0) == 0) tcp = value("--tcp");
    else if (a == "--token" || a.rfind("--token=", 0) == 0) token = value("--token");
    else break;
  }
  if (!tcp.empty()) fro::froctl::set_tcp(tcp, token);
  for (; i < argc; ++i) rest.push_back(argv[i]);
  return fro::cli::run_program("froctl",
                               "froctl [--socket PATH | --tcp HOST:PORT --token T] <command>: control frod, the rig's daemon",
                               static_cast<int>(rest.size()), rest.data());
}
