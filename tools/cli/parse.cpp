#include "tools/cli/parse.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>

namespace fro::cli {

Result<double> parse_number(const std::string& text, const std::string& option) {
  const char* begin = text.c_str();
  char* end = nullptr;
  errno = 0;
  double v = std::strtod(begin, &end);
  if (text.empty() || end == begin || *end != '\0') return InvalidArgument(option + ": '" + text + "' is not a number");
  if (std::isnan(v)) return InvalidArgument(option + ": NaN is not allowed");
  if (!std::isfinite(v) || errno == ERANGE) return InvalidArgument(option + ": '" + text + "' is not finite");
  return v;
}

Result<std::pair<double, double>> parse_pair(const std::string& text, const std::string& option) {
  const auto x = text.find_first_of("xX");
  if (x == std::string::npos) return InvalidArgument(option + ": expected WxH, got '" + text + "'");
  FRO_ASSIGN_OR_RETURN(double a, parse_number(text.substr(0, x), option));
  FRO_ASSIGN_OR_RETURN(double b, parse_number(text.substr(x + 1), option));
  return std::make_pair(a, b);
}

Result<std::pair<int, int>> parse_size(const std::string& text, const std::string& option) {
  FRO_ASSIGN_OR_RETURN(auto p, parse_pair(text, option));
  if (p.first != std::floor(p.first) || p.second != std::floor(p.second) || p.first < 1 || p.second < 1 ||
      p.first > 1e6 || p.second > 1e6)
    return InvalidArgument(option + ": expected positive whole pixel counts, got '" + text + "'");
  return std::make_pair(static_cast<int>(p.first), static_cast<int>(p.second));
}

Result<std::vector<double>> parse_list(const std::string& text, const std::string& option) {
  std::vector<double> out;
  size_t start = 0;
  while (true) {
    size_t comma = text.find(',', start);
    FRO_ASSIGN_OR_RETURN(double v, parse_number(text.substr(start, comma - start), option));
    out.push_back(v);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

Result<std::vector<std::string>> parse_names(const std::string& text, const std::string& option) {
  std::vector<std::string> out;
  if (text.empty()) return out;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    std::string item = text.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (item.empty()) return InvalidArgument(option + ": empty item in '" + text + "'");
    out.push_back(std::move(item));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

Result<std::vector<double>> parse_range_or_list(const std::string& text, const std::string& option) {
  const size_t c1 = text.find(':');
  if (c1 == std::string::npos) return parse_list(text, option);
  const size_t c2 = text.find(':', c1 + 1);
  if (c2 == std::string::npos) return InvalidArgument(option + ": expected FROM:TO:STEP, got '" + text + "'");
  FRO_ASSIGN_OR_RETURN(double from, parse_number(text.substr(0, c1), option));
  FRO_ASSIGN_OR_RETURN(double to, parse_number(text.substr(c1 + 1, c2 - c1 - 1), option));
  FRO_ASSIGN_OR_RETURN(double step, parse_number(text.substr(c2 + 1), option));
  if (!(step > 0)) return InvalidArgument(option + ": STEP must be > 0");
  if (to < from) return InvalidArgument(option + ": TO must be >= FROM");
  if ((to - from) / step > 10000) return InvalidArgument(option + ": more than 10000 values");
  std::vector<double> out;
  for (int i = 0;; ++i) {
    double v = from + i * step;
    if (v > to + step * 1e-9) break;
    out.push_back(std::abs(v) < step * 1e-12 ? 0.0 : v);
  }
  return out;
}

}  // namespace fro::cli
