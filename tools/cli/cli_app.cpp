// The only translation unit that includes CLI11 (it costs about 8 s to compile).
#include <CLI/CLI.hpp>

#include <iostream>
#include <map>

#include "tools/cli/command.h"

namespace fro::cli {

namespace {

class Cli11Options final : public Options {
 public:
  explicit Cli11Options(CLI::App* app) : app_(app) {}
  void flag(const std::string& names, bool* out, const std::string& help) override { app_->add_flag(names, *out, help); }
  void option(const std::string& names, std::string* out, const std::string& help) override {
    add_with_default(names, out, help);
  }
  void option(const std::string& names, double* out, const std::string& help) override { add_with_default(names, out, help); }
  void option(const std::string& names, int* out, const std::string& help) override { add_with_default(names, out, help); }
  void option(const std::string& names, std::vector<std::string>* out, const std::string& help) override {
    app_->add_option(names, *out, help)->take_all()->allow_extra_args(false);
  }
  void positional(const std::string& name, std::string* out, const std::string& help, bool required) override {
    auto* opt = app_->add_option(name, *out, help);
    if (required) opt->required();
  }
  void positionals(const std::string& name, std::vector<std::string>* out, const std::string& help) override {
    app_->add_option(name, *out, help);
  }

 private:
  template <typename T>
  void add_with_default(const std::string& names, T* out, const std::string& help) {
    auto* opt = app_->add_option(names, *out, help);
    opt->capture_default_str();
  }
  CLI::App* app_;
};

}  // namespace

std::vector<CommandFactory>& command_registry(const std::string& program) {
  static std::map<std::string, std::vector<CommandFactory>> registries;
  return registries[program];
}

int run_program(const std::string& program, const std::string& description, int argc, char** argv) {
  CLI::App app(description, program);
  app.require_subcommand(1);
  app.fallthrough(false);
  std::vector<std::unique_ptr<Command>> commands;
  std::map<CLI::App*, Command*> by_app;
  Context context;
  context.program = program;
  for (const auto& factory : command_registry(program)) {
    commands.push_back(factory());
    Command* cmd = commands.back().get();
    CLI::App* sub = app.add_subcommand(cmd->name(), cmd->summary());
    sub->add_flag("--json", context.json, "Print exactly one JSON object on stdout");
    Cli11Options options(sub);
    cmd->declare(options);
    by_app[sub] = cmd;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << program << ": " << e.what() << "\n";
    std::cerr << "Run '" << program << " --help' for the subcommands.\n";
    return 2;
  }
  for (auto& [sub, cmd] : by_app) {
    if (sub->parsed()) return cmd->run(context);
  }
  std::cerr << program << ": no subcommand\n";
  return 2;
}

int emit(const Context& context, const nlohmann::json& result, const std::string& human) {
  if (context.json) {
    std::cout << result.dump() << std::endl;
  } else if (!human.empty()) {
    std::cout << human;
    if (human.back() != '\n') std::cout << '\n';
  } else {
    std::cout << result.dump(2) << std::endl;
  }
  return 0;
}

int fail(const Context& context, const std::string& command, const Status& status) {
  std::cerr << context.program << " " << command << ": " << status.to_string() << std::endl;
  return 1;
}

}  // namespace fro::cli
