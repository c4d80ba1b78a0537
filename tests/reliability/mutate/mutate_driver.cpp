// A plain mutation driver for the libFuzzer targets in fuzz/, for machines where the clang fuzz
// build does not fit: link it with one fuzz/<name>_fuzz.cpp (any compiler, e.g. g++ with
// -fsanitize=address,undefined) and it feeds LLVMFuzzerTestOneInput random mutations of the seed
// corpus for a bounded time. Not coverage-guided: it finds shallow crashes, throws and aborts only.
// Not part of the CMake build (tests/reliability/CMakeLists.txt globs the folder above only).
//   mutate_driver CORPUS_DIR SECONDS [SEED [no-overflow]]
// "no-overflow" leaves out the tokens 1e309 / -1e309, which reach a known finding (numbers beyond a
// double throw out of core's parse_json; docs/RELIABILITY.md), so that a run can look past it.
// Prints "<executions> inputs in <s> s from <n> seeds"; a crash ends the process. An abort (an
// exception escaping a parser) writes the input to ./mutate-crash-input; the run is deterministic
// for a seed, so any other finding is reproduced by running again with the same arguments.
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

bool g_no_overflow = false;
const std::string* g_current = nullptr;

extern "C" void write_current_input(int) {
  if (g_current) {
    std::FILE* f = std::fopen("mutate-crash-input", "wb");
    if (f) { std::fwrite(g_current->data(), 1, g_current->size(), f); std::fclose(f); }
  }
  std::signal(SIGABRT, SIG_DFL);
  std::raise(SIGABRT);
}

std::string mutate(std::string s, std::mt19937_64& rng, const std::vector<std::string>& seeds) {
  static const char* kTokens[] = {"\"", "{", "}", "[", "]", ",", ":", "-1", "0", "1e309", "-1e309", "NaN",
                                  "null", "true", "\"\"", "99999999999999999999", "1.5", "\\u0000", "\n", "\xff"};
  const int steps = 1 + static_cast<int>(rng() % 8);
  for (int i = 0; i < steps; ++i) {
    const size_t at = s.empty() ? 0 : rng() % (s.size() + 1);
    switch (rng() % 6) {
      case 0: if (!s.empty()) s[at % s.size()] ^= static_cast<char>(1u << (rng() % 8)); break;
      case 1: if (!s.empty()) s[at % s.size()] = static_cast<char>(rng()); break;
      case 2: s.erase(at, rng() % 16); break;
      case 3: { const size_t n = rng() % 32; if (at < s.size()) s.insert(at, s.substr(at, n)); } break;
      case 4: {
        const std::string token = kTokens[rng() % (sizeof kTokens / sizeof *kTokens)];
        if (!(g_no_overflow && token.find("e309") != std::string::npos)) s.insert(at, token);
      } break;
      case 5: {  // splice in a piece of another seed
        const std::string& other = seeds[rng() % seeds.size()];
        if (!other.empty()) { const size_t from = rng() % other.size(); s.insert(at, other.substr(from, rng() % 64)); }
      } break;
    }
  }
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) { std::fprintf(stderr, "usage: %s CORPUS_DIR SECONDS [SEED]\n", argv[0]); return 2; }
  std::vector<std::string> seeds;
  for (const auto& entry : std::filesystem::directory_iterator(argv[1])) {
    if (!entry.is_regular_file()) continue;
    std::ifstream in(entry.path(), std::ios::binary);
    std::stringstream bytes;
    bytes << in.rdbuf();
    seeds.push_back(bytes.str());
  }
  if (seeds.empty()) seeds.push_back("{}");
  const double seconds = std::stod(argv[2]);
  std::signal(SIGABRT, write_current_input);
  std::mt19937_64 rng(argc > 3 ? std::stoull(argv[3]) : 1);
  g_no_overflow = argc > 4 && std::string(argv[4]) == "no-overflow";
  const auto start = std::chrono::steady_clock::now();
  long executions = 0;
  for (const std::string& seed : seeds) LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(seed.data()), seed.size()), ++executions;
  while (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() < seconds) {
    for (int batch = 0; batch < 64; ++batch, ++executions) {
      const std::string input = mutate(seeds[rng() % seeds.size()], rng, seeds);
      g_current = &input;
      LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(input.data()), input.size());
    }
  }
  std::printf("%ld inputs in %.0f s from %zu seeds\n", executions, seconds, seeds.size());
  return 0;
}
