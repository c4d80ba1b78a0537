#include "tools/cli/command.h"

int main(int argc, char** argv) {
  return fro::cli::run_program("fro", "fro: offline tool for the FRO multi-layer near-eye display prototype", argc, argv);
}
