#include "core/log.h"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

namespace fro::log {

namespace {
spdlog::logger& logger() {
  // stdout carries the one JSON object of a command; logs go to stderr.
  static std::shared_ptr<spdlog::logger> instance = [] {
    auto l = spdlog::stderr_color_mt("fro");
    l->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
    l->set_level(spdlog::level::warn);
    return l;
  }();
  return *instance;
}
}  // namespace

void set_level(Level level) {
  static constexpr spdlog::level::level_enum kMap[] = {spdlog::level::debug, spdlog::level::info,
                                                       spdlog::level::warn, spdlog::level::err, spdlog::level::off};
  logger().set_level(kMap[static_cast<int>(level)]);
}
void debug(std::string_view m) { logger().debug("{}", m); }
void info(std::string_view m) { logger().info("{}", m); }
void warn(std::string_view m) { logger().warn("{}", m); }
void error(std::string_view m) { logger().error("{}", m); }

}  // namespace fro::log
