#include "core/process_stats.h"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <string>

namespace fro {
namespace {

// Reads one "Key:   123 kB" line of /proc/self/status.
Result<std::uint64_t> status_field_bytes(const char* key) {
#ifdef __linux__
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (f == nullptr) return ErrnoError("open", "/proc/self/status", errno);
  char line[256];
  const size_t key_len = std::strlen(key);
  while (std::fgets(line, sizeof line, f) != nullptr) {
    if (std::strncmp(line, key, key_len) == 0 && line[key_len] == ':') {
      unsigned long long kb = 0;
      const int got = std::sscanf(line + key_len + 1, "%llu", &kb);
      std::fclose(f);
      if (got != 1) return ParseError(std::string("/proc/self/status: ") + key + ": no number");
      return static_cast<std::uint64_t>(kb) * 1024u;
    }
  }
  std::fclose(f);
  return NotFound(std::string("/proc/self/status: no ") + key + " line");
#else
  return Unsupported(std::string("process memory figures (") + key + ") need Linux /proc");
#endif
}

}  // namespace

Result<std::uint64_t> peak_rss_bytes() { return status_field_bytes("VmHWM"); }
Result<std::uint64_t> current_rss_bytes() { return status_field_bytes("VmRSS"); }

Status reset_peak_rss() {
#ifdef __linux__
  std::FILE* f = std::fopen("/proc/self/clear_refs", "w");
  if (f == nullptr) return Unsupported(std::string("cannot reset the peak RSS: /proc/self/clear_refs: ") + std::strerror(errno));
  const bool ok = std::fputs("5", f) >= 0;
  const bool closed = std::fclose(f) == 0;
  if (!ok || !closed) return Unsupported("cannot reset the peak RSS: the kernel refused writing 5 to /proc/self/clear_refs");
  return Status::Ok();
#else
  return Unsupported("resetting the peak RSS needs Linux /proc");
#endif
}

void keep_freed_memory() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
#endif
}

}  // namespace fro
