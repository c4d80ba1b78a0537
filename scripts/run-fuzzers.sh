#!/usr/bin/env bash
# Runs every libFuzzer target in <build>/bin for a bounded time each; fails on any finding.
#   scripts/run-fuzzers.sh BUILD_DIR SECONDS_EACH
set -euo pipefail
build=${1:?build dir}; seconds=${2:-30}
root=$(cd "$(dirname "$0")/.." && pwd)
shopt -s nullglob
found=0
for fuzzer in "$build"/bin/fuzz_*; do
  name=${fuzzer##*/fuzz_}
  seeds="$root/fuzz/corpus/$name"
  work=$(mktemp -d)
  [ -d "$seeds" ] && cp -r "$seeds"/. "$work"/ 2>/dev/null || true
  echo "fuzz_$name: ${seconds}s"
  if ! "$fuzzer" -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
        -artifact_prefix="$build/fuzz-$name-" "$work" > "$build/fuzz-$name.log" 2>&1; then
    echo "fuzz_$name: FINDING (see $build/fuzz-$name.log)"; tail -40 "$build/fuzz-$name.log"; found=1
  else
    grep -E "stat::number_of_executed_units|cov:" "$build/fuzz-$name.log" | tail -2 || true
  fi
  rm -rf "$work"
done
exit $found
