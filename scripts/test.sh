#!/usr/bin/env bash
# Builds fro and passes its tests: the README's test command, and what .ci/run calls.
#   stages (FRO_TEST_STAGES, default "default asan tsan fuzz"):
#     default  RelWithDebInfo, x86-64-v3, the whole suite
#     asan     ASan + UBSan build of everything; the whole suite, the crash-safety rounds included
#              (only a test labelled "no_sanitizer" would stay out; FRO_ASAN_LABELS=<regex> runs only
#              the tests with those labels)
#     tsan     TSan build of the threaded suites, every test labelled "threads" (FRO_TSAN_LABELS)
#     fuzz     libFuzzer targets (clang; the libraries they call are instrumented too), each run for
#              FRO_FUZZ_SECONDS (default 20) from fuzz/corpus/<name>/; a finding fails the stage
# The sanitizer stages compile at -O1 -g1 (sanitized_flags), as the sanitizers' own documentation
# advises: line tables are all their stack traces need, and -O2 -g took about half as long again.
# The suite's bit-for-bit tests then also check that the solver's bits do not lean on gcc fusing
# a * b + c, which it does only from -O2 on.
# What each stage covers, its time on 2 cores and what it found:
# docs/RELIABILITY.md, "CI stages". Each stage's build and test times are printed at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

bash scripts/install-deps.sh
jobs=${FRO_JOBS:-$(nproc)}
stages=${FRO_TEST_STAGES:-"default asan tsan fuzz"}
asan_labels=${FRO_ASAN_LABELS:-all}
tsan_labels=${FRO_TSAN_LABELS:-threads}
fuzz_seconds=${FRO_FUZZ_SECONDS:-20}
export CTEST_OUTPUT_ON_FAILURE=1
# ctest runs two suites at once on two cores: OpenMP threads that spin at barriers would steal the
# other suite's core (docs/PERFORMANCE.md, "OpenMP's spinning threads").
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
# Sanitizer suppressions, third-party uninstrumented code only (each entry says what was seen).
supp=$root/scripts/sanitizers

configure_and_build() {  # dir, "targets" (empty: all), extra cmake args...
  local dir=$1 targets=$2; shift 2
  cmake -S "$root" -B "$dir" -G Ninja "$@" > "$dir.configure.log" 2>&1 || { cat "$dir.configure.log"; return 1; }
  if [ -n "$targets" ]; then cmake --build "$dir" -j "$jobs" --target $targets; else cmake --build "$dir" -j "$jobs"; fi
}
# The asan stage builds everything (FRO_ASAN_TARGETS narrows it, with FRO_ASAN_LABELS).
asan_targets=${FRO_ASAN_TARGETS:-""}
# The tsan stage builds the executables holding a test labelled "threads" (test_daemon brings frod and
# froctl, which its process tests start).
tsan_targets=${FRO_TSAN_TARGETS:-"test_daemon test_sim test_solver test_perf test_firmware_host_usb"}

# Sanitizer builds: -O1 -g1 in place of RelWithDebInfo's -O2 -g (asserts stay off, as there).
sanitized_flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG"
  "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG")

summary=""
timed() {  # label, command...: runs the command and notes its wall time for the summary
  local label=$1 start=$SECONDS; shift
  "$@"
  summary+="  $label: $((SECONDS - start)) s"$'\n'
}

for stage in $stages; do
  echo "=== fro test stage: $stage"
  case $stage in
    default)
      timed "default build" configure_and_build build ""
      timed "default tests" env -C build ctest -j "$jobs" --timeout 600
      ;;
    asan)
      if [ "$asan_labels" = all ]; then label_args=(-LE no_sanitizer); else label_args=(-L "$asan_labels"); fi
      timed "asan build" configure_and_build build-asan "$asan_targets" -DFRO_SANITIZE=address,undefined -DFRO_BUILD_BENCHMARKS=OFF "${sanitized_flags[@]}"
      timed "asan tests" env -C build-asan ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
        ctest -j "$jobs" --timeout 900 "${label_args[@]}"
      ;;
    tsan)
      timed "tsan build" configure_and_build build-tsan "$tsan_targets" -DFRO_SANITIZE=thread -DFRO_BUILD_BENCHMARKS=OFF "${sanitized_flags[@]}"
      # Threaded tests only (label "threads"). OMP_THREAD_LIMIT=1: libgomp is not instrumented, so TSan
      # cannot see how it orders a parallel region's threads and reports every multi-threaded region
      # as racing (seen in sim/render.cpp and the stream's align stage); OpenMP regions therefore run
      # on one thread here, and their 1-vs-2-thread results are checked by the default stage's
      # Parallel* and Determinism tests. fro's own threads are checked in full.
      timed "tsan tests" env -C build-tsan TSAN_OPTIONS="halt_on_error=1:suppressions=$supp/tsan.supp" OMP_THREAD_LIMIT=1 \
        ctest -j "$jobs" --timeout 900 -L "$tsan_labels"
      ;;
    fuzz)
      # The libraries the fuzzers call are built with coverage instrumentation (fuzzer-no-link), so
      # the fuzzers see inside the parsers; only the fuzz_* targets and what they link are built
      # (fuzz/CMakeLists.txt).
      fuzzers=$(cd fuzz && ls *_fuzz.cpp | sed 's/_fuzz.cpp$//; s/^/fuzz_/')
      timed "fuzz build" configure_and_build build-fuzz "$fuzzers" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang \
        -DFRO_BUILD_FUZZERS=ON -DFRO_BUILD_TESTS=OFF -DFRO_BUILD_BENCHMARKS=OFF -DFRO_SANITIZE=fuzzer-no-link,address,undefined "${sanitized_flags[@]}"
      timed "fuzz runs" bash scripts/run-fuzzers.sh build-fuzz "$fuzz_seconds"
      ;;
    *) echo "unknown stage '$stage'" >&2; exit 2 ;;
  esac
done
echo "=== fro tests: all stages passed ($stages) in $SECONDS s"
printf '%s' "$summary"
