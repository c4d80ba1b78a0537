#include "core/process_stats.h"
#include "tools/cli/command.h"

int main(int argc, char** argv) {
  fro::keep_freed_memory();  // a stream's per-frame buffers reused, not page-faulted anew
  return fro::cli::run_program("fro", "fro: offline tool for the FRO multi-layer near-eye display prototype", argc, argv);
}
