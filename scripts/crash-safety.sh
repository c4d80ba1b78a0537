#!/usr/bin/env bash
# Crash safety (issue 11): kill frod with SIGKILL at random points during calibration and during
# streaming, N rounds (default 100), and check after each kill that
#   - the calibration file is byte-identical to the previous one, or a complete new one that frod's
#     own strict reader (core/calibration_file.h, read at start-up) accepts and python's json parses
#     with the schema's keys;
#   - frod restarts clean on the same socket path (the killed frod's stale socket file is left in
#     place): it starts, answers `status` with state idle and the calibration loaded, and stops on
#     SIGTERM with exit status 0.
# Rounds alternate: even rounds run a colour calibration, odd rounds stream the builtin Fig. 4 scene.
# The kill delay is uniform in [0, 1.1 T], T the job's duration measured in round 0 (calibration) or
# a fixed streaming window, so some kills land after the job ended (the "new file" outcome).
#
#   scripts/crash-safety.sh [N]
# Environment: FRO_BIN_DIR (folder with frod and froctl; default build/bin), CRASH_FRAMES (colour
# calibration frames averaged per capture; default 1, the fast setting), CRASH_STREAM_S (streaming
# kill window, default 3), CRASH_SEED (for $RANDOM), CRASH_KEEP=1 keeps the work folder.
# Prints the counts and a final JSON line; exit 1 on any failure, 77 (skip) without frod or froctl.
set -uo pipefail
rounds=${1:-100}
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${FRO_BIN_DIR:-$root/build/bin}
frames=${CRASH_FRAMES:-1}
stream_window_s=${CRASH_STREAM_S:-3}
[ -n "${CRASH_SEED:-}" ] && RANDOM=$CRASH_SEED
frod=$bin/frod froctl=$bin/froctl
for tool in "$frod" "$froctl" python3; do
  command -v "$tool" > /dev/null || { echo "crash-safety: $tool not found (set FRO_BIN_DIR)" >&2; exit 77; }
done

work=$(mktemp -d "${TMPDIR:-/tmp}/fro-crash.XXXXXX")
sock=$work/frod.sock calib=$work/calib.json prev=$work/previous.json config=$work/rig.json
frod_pid=""
cleanup() {
  [ -n "$frod_pid" ] && kill -9 "$frod_pid" 2> /dev/null
  if [ "${CRASH_KEEP:-0}" = 1 ]; then echo "crash-safety: work folder kept: $work" >&2; else rm -rf "$work"; fi
}
trap cleanup EXIT

# The embedded default config (the simulated rig), with the calibration file in the work folder.
"$frod" --print-config | python3 -c '
import json, sys
c = json.load(sys.stdin)
c["calibration_file"] = sys.argv[1]
json.dump(c, open(sys.argv[2], "w"), indent=1)' "$calib" "$config" || { echo "crash-safety: cannot write the config" >&2; exit 2; }

now() { date +%s.%N; }
ctl() { "$froctl" --socket "$sock" "$@"; }
log() { echo "crash-safety: $*" >&2; }

# Starts frod on $sock; waits until it answers (30 s at most). Sets frod_pid.
start_frod() {
  "$frod" --config "$config" --socket "$sock" --log-level warn >> "$work/frod.log" 2>&1 &
  frod_pid=$!
  local deadline=$(( $(date +%s) + 30 ))
  until ctl status --json > "$work/status.json" 2> /dev/null; do
    if ! kill -0 "$frod_pid" 2> /dev/null; then wait "$frod_pid"; log "frod exited at start-up (status $?)"; frod_pid=""; return 1; fi
    [ "$(date +%s)" -ge "$deadline" ] && { log "frod did not answer within 30 s"; return 1; }
    sleep 0.1
  done
}

# Checks the calibration file: 0 = byte-identical to the previous one, 1 = a complete new one,
# 2 = neither (a failure; the reason on stderr).
check_file() {
  if cmp -s "$calib" "$prev"; then return 0; fi
  python3 - "$calib" "$prev" << 'EOF' || return 2
import json, sys
new, old = (json.load(open(p)) for p in sys.argv[1:3])
for key in ("schema_version", "rig_id", "written_utc", "color"):
    if key not in new: sys.exit(f"calibration file lacks '{key}'")
if new["schema_version"] != 1: sys.exit("schema_version %r" % new["schema_version"])
if new["written_utc"] == old["written_utc"] and new != old: sys.exit("changed without a new written_utc")
layers = new["color"].get("results", {}).get("layers")
if not isinstance(layers, list) or len(layers) != 2: sys.exit("color.results.layers is not 2 layers")
if not isinstance(new.get("alignment"), dict): sys.exit("calibration file lacks the display alignment")
EOF
  return 1
}

# After a kill: the file check, then a clean restart on the stale socket, status idle with the
# calibration loaded, SIGTERM, exit 0. Sets outcome ("old" or "new"); returns 1 on failure.
after_kill() {
  outcome=""
  check_file; case $? in 0) outcome=old ;; 1) outcome=new ;; *) log "round $1: bad calibration file"; return 1 ;; esac
  [ -S "$sock" ] && stale=$((stale + 1))
  leftovers=$(find "$work" -maxdepth 1 -name '.calib.json.tmp.*' | wc -l)
  temp_left=$((temp_left + leftovers))
  rm -f "$work"/.calib.json.tmp.*
  start_frod || { log "round $1: frod did not restart"; return 1; }
  python3 - "$work/status.json" << 'EOF' || { log "round $1: status after restart: $(head -c 400 "$work/status.json")"; return 1; }
import json, sys
s = json.load(open(sys.argv[1]))
if s["state"] != "idle": sys.exit("state " + s["state"])
c = s["rig"]["calibration"]
if not c.get("loaded_color"): sys.exit("calibration not loaded: %r" % c)
EOF
  kill -TERM "$frod_pid"; wait "$frod_pid"; local rc=$?; frod_pid=""
  [ "$rc" = 0 ] || { log "round $1: frod exited $rc on SIGTERM"; return 1; }
  [ -e "$sock" ] && { log "round $1: socket file left after SIGTERM"; return 1; }
  return 0
}

# Round 0 (not counted): a colour calibration makes the previous file and times the job the rounds
# kill (CRASH_AXIS=1 adds an axis calibration to the previous file: about a minute more).
start_frod || exit 1
if [ "${CRASH_AXIS:-0}" = 1 ]; then
  ctl calibrate axis --json > "$work/axis.json" || { log "initial axis calibration failed"; exit 1; }
fi
t0=$(now)
ctl calibrate color --frames "$frames" --json > "$work/color.json" || { log "initial colour calibration failed"; exit 1; }
calib_s=$(python3 -c "print($(now) - $t0)")
kill -TERM "$frod_pid"; wait "$frod_pid"; frod_pid=""
cp "$calib" "$prev"
log "previous file made; colour calibration takes ${calib_s} s; $rounds rounds"

killed_calib=0 killed_calib_after_done=0 killed_stream=0 old=0 new=0 failures=0 stale=0 temp_left=0
started=$(now)
for ((round = 1; round <= rounds; round++)); do
  cp "$prev" "$calib"
  if ! start_frod; then failures=$((failures + 1)); continue; fi
  if ((round % 2 == 1)); then
    kind=calibration
    seed=$((RANDOM * 32768 + RANDOM))
    delay=$(python3 -c "import random; print(round(random.Random($seed).uniform(0, 1.1 * $calib_s), 3))")
    ctl calibrate color --frames "$frames" --json > /dev/null 2>&1 &
    client=$!
  else
    kind=streaming
    ctl load-scene builtin:fig4 --json > /dev/null && ctl stream start --json > /dev/null \
      || { log "round $round: stream did not start"; failures=$((failures + 1)); }
    seed=$((RANDOM * 32768 + RANDOM))
    delay=$(python3 -c "import random; print(round(random.Random($seed).uniform(0, $stream_window_s), 3))")
    client=""
  fi
  sleep "$delay"
  kill -9 "$frod_pid"; wait "$frod_pid" 2> /dev/null; frod_pid=""
  if [ "$kind" = calibration ]; then
    if kill -0 "$client" 2> /dev/null; then killed_calib=$((killed_calib + 1)); else killed_calib_after_done=$((killed_calib_after_done + 1)); fi
    wait "$client" 2> /dev/null
  else
    killed_stream=$((killed_stream + 1))
  fi
  if after_kill "$round"; then
    [ "$outcome" = old ] && old=$((old + 1)) || new=$((new + 1))
    [ "$kind" = streaming ] && [ "$outcome" = new ] && { log "round $round: streaming changed the file"; failures=$((failures + 1)); }
  else
    failures=$((failures + 1))
  fi
  log "round $round/$rounds: $kind, killed after ${delay:0:5} s: ${outcome:-FAILED}"
done
elapsed=$(python3 -c "print(round($(now) - $started, 1))")

echo "rounds: $rounds; killed during calibration: $killed_calib; killed after the calibration finished: $killed_calib_after_done; killed during streaming: $killed_stream"
echo "calibration file old: $old; new: $new; stale sockets restarted over: $stale; temporary files left by a kill: $temp_left; failures: $failures"
printf '{"class":"CRASH_SAFETY","rounds":%d,"killed_during_calibration":%d,"killed_after_calibration":%d,"killed_during_streaming":%d,"file_old":%d,"file_new":%d,"stale_sockets":%d,"temp_files_left":%d,"failures":%d,"calibration_s":%s,"seconds":%s}\n' \
  "$rounds" "$killed_calib" "$killed_calib_after_done" "$killed_stream" "$old" "$new" "$stale" "$temp_left" "$failures" "$calib_s" "$elapsed"
[ "$failures" = 0 ]
