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

// Has the allocator keep freed memory for reuse (glibc: a fixed mmap threshold of 64 MiB and a trim
// threshold of 256 MiB) instead of handing it back to the kernel. Why: glibc's default moves its
// mmap threshold as blocks are freed, so a stream's per-frame buffers (the target renderer's
// per-gaze models: megabytes a frame) came as fresh pages in some runs and not in others, and their
// page faults took 20-25 ms of a 6 ms target render (docs/PERFORMANCE.md, session 8). Called by the
// executables' main(); elsewhere (another C library) it does nothing.
void keep_freed_memory();

}  // namespace fro
