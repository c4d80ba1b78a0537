// Logging to stderr. spdlog lives only in log.cpp (it costs ~8 s to compile per translation unit).
#pragma once

#include <string_view>

namespace fro::log {

enum class Level { kDebug, kInfo, kWarn, kError, kOff };

void set_level(Level level);
void debug(std::string_view message);
void info(std::string_view message);
void warn(std::string_view message);
void error(std::string_view message);

}  // namespace fro::log
