#!/usr/bin/env bash
# Builds fro and passes its tests: the README's test command, and what .ci/run calls.
#   stages (FRO_TEST_STAGES, default "default asan tsan fuzz"):
#     default  RelWithDebInfo, x86-64-v3, the whole suite
#     asan     ASan + UBSan build, the whole suite
#     tsan     TSan build, the threaded suites (label "threads")
#     fuzz     libFuzzer targets (clang), each for a bounded time
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

bash scripts/install-deps.sh
jobs=${FRO_JOBS:-$(nproc)}
stages=${FRO_TEST_STAGES:-"default asan tsan fuzz"}
export CTEST_OUTPUT_ON_FAILURE=1

configure_and_build() {  # dir, extra cmake args...
  local dir=$1; shift
  cmake -S "$root" -B "$dir" -G Ninja "$@" > "$dir.configure.log" 2>&1 || { cat "$dir.configure.log"; return 1; }
  cmake --build "$dir" -j "$jobs"
}

for stage in $stages; do
  echo "=== fro test stage: $stage"
  case $stage in
    default)
      configure_and_build build
      (cd build && ctest -j "$jobs" --timeout 600)
      ;;
    asan)
      configure_and_build build-asan -DFRO_SANITIZE=address,undefined -DFRO_BUILD_BENCHMARKS=OFF
      (cd build-asan && ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
         ctest -j "$jobs" --timeout 900 -LE no_sanitizer)
      ;;
    tsan)
      configure_and_build build-tsan -DFRO_SANITIZE=thread -DFRO_BUILD_BENCHMARKS=OFF
      if (cd build-tsan && ctest -N -L threads | grep -q "Total Tests: [1-9]"); then
        (cd build-tsan && TSAN_OPTIONS=halt_on_error=1 ctest -j "$jobs" --timeout 900 -L threads)
      else
        echo "tsan: no suite is labelled 'threads' yet"
      fi
      ;;
    fuzz)
      if [ -f fuzz/CMakeLists.txt ]; then
        # Every library is built with coverage instrumentation (fuzzer-no-link), so the fuzzers see
        # inside the parsers they call; only the fuzz_* targets are built.
        cmake -S "$root" -B build-fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang \
          -DFRO_BUILD_FUZZERS=ON -DFRO_BUILD_TESTS=OFF -DFRO_BUILD_BENCHMARKS=OFF \
          -DFRO_SANITIZE=fuzzer-no-link,address,undefined > build-fuzz.configure.log 2>&1 || { cat build-fuzz.configure.log; exit 1; }
        cmake --build build-fuzz -j "$jobs" --target $(cd fuzz && ls *_fuzz.cpp | sed 's/_fuzz.cpp$//; s/^/fuzz_/')
        bash scripts/run-fuzzers.sh build-fuzz "${FRO_FUZZ_SECONDS:-30}"
      else
        echo "fuzz: no fuzz/ targets yet"
      fi
      ;;
    *) echo "unknown stage '$stage'" >&2; exit 2 ;;
  esac
done
echo "=== fro tests: all stages passed ($stages)"
