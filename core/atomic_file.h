// Files that must never be seen half-written (calibration, solution.json, reports).
#pragma once

#include <string>
#include <string_view>

#include "core/status.h"

namespace fro {

// Writes `contents` to a temporary file beside `path`, fsyncs it, renames it over `path` and fsyncs
// the folder. A crash at any point leaves either the old file or the new one, never a mix.
Status write_file_atomic(const std::string& path, std::string_view contents);

// Creates folder `dir` and its parents where missing. Why a helper: a command that writes its
// results after minutes of work makes its output folder first, so that a bad path fails before the
// work, not after; `option` names the flag in the error.
Status make_folder(const std::string& dir, const std::string& option);

// Reads a whole file, refusing files larger than `max_bytes` before reading them.
Result<std::string> read_file(const std::string& path, size_t max_bytes = 64u << 20);

}  // namespace fro
