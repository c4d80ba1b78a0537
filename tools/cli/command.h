// Subcommands without CLI11 in their headers: a command declares its options through this small
// interface, and cli_app.cpp (the one translation unit that includes CLI11) builds the parser.
//
// Every subcommand gets --json (print exactly one JSON object on stdout) and --help for free.
// Exit codes: 0 success; 1 the command failed (a Status, printed on stderr); 2 a usage error.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"

namespace fro::cli {

class Options {
 public:
  virtual ~Options() = default;
  virtual void flag(const std::string& names, bool* out, const std::string& help) = 0;
  virtual void option(const std::string& names, std::string* out, const std::string& help) = 0;
  virtual void option(const std::string& names, double* out, const std::string& help) = 0;
  virtual void option(const std::string& names, int* out, const std::string& help) = 0;
  // Repeatable: --panel A --panel B.
  virtual void option(const std::string& names, std::vector<std::string>* out, const std::string& help) = 0;
  // Positional arguments, in declaration order. `required` ones make a missing value a usage error.
  virtual void positional(const std::string& name, std::string* out, const std::string& help, bool required) = 0;
  virtual void positionals(const std::string& name, std::vector<std::string>* out, const std::string& help) = 0;
};

struct Context {
  bool json = false;
  std::string program;  // "fro", "froctl"
};

class Command {
 public:
  virtual ~Command() = default;
  virtual std::string name() const = 0;
  virtual std::string summary() const = 0;
  virtual void declare(Options& options) = 0;
  // Returns the exit code. Use emit()/fail() below to print.
  virtual int run(const Context& context) = 0;
};

using CommandFactory = std::function<std::unique_ptr<Command>()>;

// A registry per program; commands add themselves with FRO_REGISTER_COMMAND(program, Type).
std::vector<CommandFactory>& command_registry(const std::string& program);

// Parses argv, runs the chosen command, returns the exit code.
int run_program(const std::string& program, const std::string& description, int argc, char** argv);

// Prints `result` as one JSON object on stdout with --json, else `human` (or the JSON, indented,
// when `human` is empty). Returns 0.
int emit(const Context& context, const nlohmann::json& result, const std::string& human = "");
// Prints "<program> <command>: <status>" on stderr. Returns 1.
int fail(const Context& context, const std::string& command, const Status& status);

}  // namespace fro::cli

#define FRO_REGISTER_COMMAND(program, Type)                                                                  \
  static const bool FRO_CONCAT(fro_registered_command_, __LINE__) = [] {                                    \
    ::fro::cli::command_registry(program).push_back([] { return std::unique_ptr<::fro::cli::Command>(new Type()); }); \
    return true;                                                                                            \
  }()
