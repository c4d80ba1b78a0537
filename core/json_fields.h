// Strict reading of JSON objects from outside (scenes, rig configs, calibration files, requests).
// Every error names the field by its path ("planes[1].depth_d: must be finite"), and keys the
// reader never asked for are refused, so a misspelt key is an error rather than a silent default.
#pragma once

#include <initializer_list>
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"

namespace fro {

// Parses JSON text; a syntax error names the byte offset. `what` names the source in messages.
Result<nlohmann::json> parse_json(std::string_view text, std::string_view what);
// Reads and parses a file (refusing files over `max_bytes`).
Result<nlohmann::json> read_json_file(const std::string& path, size_t max_bytes = 16u << 20);

struct NumberRange {
  double min = -std::numeric_limits<double>::infinity();
  double max = std::numeric_limits<double>::infinity();
  bool min_exclusive = false;
};

// Reads fields of one JSON object. The first problem is kept; later reads return defaults, and
// finish() reports it (or the first unknown key). Reading stays linear: no exceptions escape.
class JsonFields {
 public:
  JsonFields(const nlohmann::json& object, std::string path);

  bool has(const std::string& key) const;

  // Required fields: a missing key is an error.
  double number(const std::string& key, NumberRange range = {});
  int integer(const std::string& key, NumberRange range = {});
  std::string string(const std::string& key);
  bool boolean(const std::string& key);
  std::vector<double> numbers(const std::string& key, NumberRange range = {});
  const nlohmann::json& object(const std::string& key);
  const nlohmann::json& array(const std::string& key);

  // Optional fields: the fallback when the key is absent; still an error when present but wrong.
  double number_or(const std::string& key, double fallback, NumberRange range = {});
  int integer_or(const std::string& key, int fallback, NumberRange range = {});
  std::string string_or(const std::string& key, std::string fallback);
  bool boolean_or(const std::string& key, bool fallback);

  // Records an error about `key` found by the caller's own checks.
  void fail(const std::string& key, const std::string& problem);
  // Records an error unless `value` is one of `choices`, naming them all.
  void check_choice(const std::string& key, const std::string& value, std::initializer_list<const char*> choices);
  // The path of a child, for nested readers: "planes[2]" or "camera.sensor".
  std::string child_path(const std::string& key) const;
  std::string child_path(const std::string& key, size_t index) const;

  bool ok() const { return status_.ok(); }
  // The first error, or an unknown key, or Ok.
  Status finish();

 private:
  const nlohmann::json* find(const std::string& key, bool required);
  double checked_number(const std::string& key, const nlohmann::json& v, NumberRange range);

  const nlohmann::json& object_;
  std::string path_;
  std::set<std::string> read_;
  Status status_;
};

}  // namespace fro
