#include "core/json_fields.h"

#include <cmath>
#include <sstream>

#include "core/atomic_file.h"

namespace fro {

namespace {
const nlohmann::json& null_json() {
  static const nlohmann::json kNull;
  return kNull;
}
const nlohmann::json& empty_array() {
  static const nlohmann::json kEmpty = nlohmann::json::array();
  return kEmpty;
}
std::string describe_range(NumberRange r) {
  std::ostringstream os;
  bool lo = std::isfinite(r.min), hi = std::isfinite(r.max);
  if (lo && hi) os << "in " << (r.min_exclusive ? "(" : "[") << r.min << ", " << r.max << "]";
  else if (lo) os << (r.min_exclusive ? "> " : ">= ") << r.min;
  else if (hi) os << "<= " << r.max;
  return os.str();
}
}  // namespace

Result<nlohmann::json> parse_json(std::string_view text, std::string_view what) {
  try {
    return nlohmann::json::parse(text.begin(), text.end());
  } catch (const nlohmann::json::parse_error& e) {
    return ParseError(std::string(what) + ": not valid JSON at byte " + std::to_string(e.byte) + ": " + e.what());
  } catch (const nlohmann::json::exception& e) {
    // e.g. out_of_range 406: a number beyond a double (1e309) is refused, not thrown past us.
    return ParseError(std::string(what) + ": not valid JSON: " + e.what());
  }
}

Result<nlohmann::json> read_json_file(const std::string& path, size_t max_bytes) {
  FRO_ASSIGN_OR_RETURN(std::string text, read_file(path, max_bytes));
  return parse_json(text, path);
}

JsonFields::JsonFields(const nlohmann::json& object, std::string path) : object_(object), path_(std::move(path)) {
  if (!object_.is_object()) status_ = ParseError((path_.empty() ? std::string("document") : path_) + ": must be a JSON object");
}

bool JsonFields::has(const std::string& key) const { return object_.is_object() && object_.contains(key); }

std::string JsonFields::child_path(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
std::string JsonFields::child_path(const std::string& key, size_t index) const {
  return child_path(key) + "[" + std::to_string(index) + "]";
}

void JsonFields::fail(const std::string& key, const std::string& problem) {
  if (status_.ok()) status_ = ParseError(child_path(key) + ": " + problem);
}

void JsonFields::check_choice(const std::string& key, const std::string& value, std::initializer_list<const char*> choices) {
  for (const char* c : choices)
    if (value == c) return;
  std::string list;
  for (const char* c : choices) list += (list.empty() ? "" : ", ") + std::string(c);
  fail(key, "must be one of " + list + ", got '" + value + "'");
}

const nlohmann::json* JsonFields::find(const std::string& key, bool required) {
  read_.insert(key);
  if (!status_.ok()) return nullptr;
  auto it = object_.find(key);
  if (it == object_.end()) {
    if (required) fail(key, "missing (required)");
    return nullptr;
  }
  return &*it;
}

double JsonFields::checked_number(const std::string& key, const nlohmann::json& v, NumberRange range) {
  if (!v.is_number()) {
    fail(key, std::string("must be a number, got ") + v.type_name());
    return 0;
  }
  double x = v.get<double>();
  if (!std::isfinite(x)) {
    fail(key, "must be finite");
    return 0;
  }
  bool below = range.min_exclusive ? !(x > range.min) : !(x >= range.min);
  if (below || x > range.max) {
    std::ostringstream os;
    os << "must be " << describe_range(range) << ", got " << x;
    fail(key, os.str());
    return 0;
  }
  return x;
}

double JsonFields::number(const std::string& key, NumberRange range) {
  const nlohmann::json* v = find(key, true);
  return v ? checked_number(key, *v, range) : 0;
}

int JsonFields::integer(const std::string& key, NumberRange range) {
  const nlohmann::json* v = find(key, true);
  if (!v) return 0;
  if (!v->is_number_integer()) {
    fail(key, std::string("must be an integer, got ") + v->type_name());
    return 0;
  }
  return static_cast<int>(checked_number(key, *v, range));
}

std::string JsonFields::string(const std::string& key) {
  const nlohmann::json* v = find(key, true);
  if (!v) return {};
  if (!v->is_string()) {
    fail(key, std::string("must be a string, got ") + v->type_name());
    return {};
  }
  return v->get<std::string>();
}

bool JsonFields::boolean(const std::string& key) {
  const nlohmann::json* v = find(key, true);
  if (!v) return false;
  if (!v->is_boolean()) {
    fail(key, std::string("must be true or false, got ") + v->type_name());
    return false;
  }
  return v->get<bool>();
}

std::vector<double> JsonFields::numbers(const std::string& key, NumberRange range) {
  const nlohmann::json& a = array(key);
  std::vector<double> out;
  for (size_t i = 0; i < a.size() && status_.ok(); ++i) {
    std::string item = key + "[" + std::to_string(i) + "]";
    out.push_back(checked_number(item, a[i], range));
  }
  return out;
}

const nlohmann::json& JsonFields::object(const std::string& key) {
  const nlohmann::json* v = find(key, true);
  if (!v) return null_json();
  if (!v->is_object()) {
    fail(key, std::string("must be an object, got ") + v->type_name());
    return null_json();
  }
  return *v;
}

const nlohmann::json& JsonFields::array(const std::string& key) {
  const nlohmann::json* v = find(key, true);
  if (!v) return empty_array();
  if (!v->is_array()) {
    fail(key, std::string("must be an array, got ") + v->type_name());
    return empty_array();
  }
  return *v;
}

double JsonFields::number_or(const std::string& key, double fallback, NumberRange range) {
  const nlohmann::json* v = find(key, false);
  return v ? checked_number(key, *v, range) : fallback;
}

int JsonFields::integer_or(const std::string& key, int fallback, NumberRange range) {
  if (!has(key)) {
    read_.insert(key);
    return fallback;
  }
  return integer(key, range);
}

std::string JsonFields::string_or(const std::string& key, std::string fallback) {
  if (!has(key)) {
    read_.insert(key);
    return fallback;
  }
  return string(key);
}

bool JsonFields::boolean_or(const std::string& key, bool fallback) {
  if (!has(key)) {
    read_.insert(key);
    return fallback;
  }
  return boolean(key);
}

Status JsonFields::finish() {
  if (!status_.ok()) return status_;
  for (auto it = object_.begin(); it != object_.end(); ++it) {
    if (!read_.count(it.key())) return ParseError(child_path(it.key()) + ": unknown key");
  }
  return Status::Ok();
}

}  // namespace fro
