// Parsing of the value forms the commands share. Each error names the option it came from.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "core/status.h"

namespace fro::cli {

// "1.5" -> 1.5; refuses trailing junk, NaN and infinity.
Result<double> parse_number(const std::string& text, const std::string& option);
// "38x19" -> {38, 19}.
Result<std::pair<double, double>> parse_pair(const std::string& text, const std::string& option);
// "700x350" -> {700, 350}; both positive integers.
Result<std::pair<int, int>> parse_size(const std::string& text, const std::string& option);
// "1.0,0.4" -> {1.0, 0.4}.
Result<std::vector<double>> parse_list(const std::string& text, const std::string& option);
// "a,b" -> {"a", "b"}; "" -> {}. Empty items ("a,,b") are refused.
Result<std::vector<std::string>> parse_names(const std::string& text, const std::string& option);
// "-15:15:5" -> {-15, -10, ..., 15}; also accepts a plain list "0,5,10".
Result<std::vector<double>> parse_range_or_list(const std::string& text, const std::string& option);

}  // namespace fro::cli
