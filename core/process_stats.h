// What the running process has used: peak resident memory (for the benchmarks' "peak RSS" figures).
// Linux only (/proc); elsewhere the functions report Unsupported.
#pragma once

#include <cstdint>

#include "core/status.h"

namespace fro {

// Peak resident set size of this process so far (VmHWM), in bytes.
Result<std::uint64_t> peak_rss_bytes();
// Current resident set size (VmRSS), in bytes.
Result<std::uint64_t> current_rss_bytes();
// Resets the peak to the current resident size (writes "5" to /proc/self/clear_refs), so that one
// phase of a run can be measured on its own. Fails with Unsupported where the kernel refuses.
Status reset_peak_rss();

}  // namespace fro
