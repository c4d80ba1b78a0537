#!/usr/bin/env bash
# The main job's session (called by scripts/bench-session.sh once build/bin/frod and froctl exist):
# starts frod on the simulated rig and runs a bench session end to end through froctl:
#   1. the axis calibration   2. the colour calibration   3. a scene solved with FRO, RO, LFS and
#   blending   4. a capture sweep over stage angles   5. 10 s of streaming
# then writes OUT/report.html. Each step's froctl --json output goes to OUT/<step>.json; a step that
# fails leaves OUT/<step>.err with the reason instead, the session goes on with what it can, and the
# report lists what was skipped and why. Usage: scripts/session.sh OUT_DIR
set -uo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: scripts/session.sh OUT_DIR}
mkdir -p "$out"
out=$(cd "$out" && pwd)
bin=${FRO_BIN_DIR:-build/bin}
# Pupil samples per side for the metrics and contrast curves of each solve. The solves themselves
# use the rig's 11 x 11 (the project's default); measuring at 11 x 11 costs about 3 min per method
# on dev-2c, so the session measures at 5 x 5 (docs/BENCHMARKS.md, daemon section, gives both).
eval_pupil=${FRO_EVAL_PUPIL_SAMPLES:-5}
frod=$bin/frod
froctl=$bin/froctl
t_start=$(date +%s.%N)
started_utc=$(date -u +%Y-%m-%dT%H:%M:%SZ)

# A private socket for this session (Unix socket paths are limited to 107 bytes).
sock_dir=$(mktemp -d /tmp/fro-session.XXXXXX)
sock=$sock_dir/frod.sock
ctl() { "$froctl" --socket "$sock" "$@"; }

# The simulated system 2 rig, with the calibration file kept in the output folder. The stage's
# simulated clock runs 4x real time so homing and moves do not dominate the session.
cat > "$out/rig.json" <<'EOF'
{
  "schema": 1,
  "rig_id": "sim-system2",
  "layers": [
    {"depth_d": 1.0, "panel": "sim:0", "res": [700, 350], "fov_deg": [38, 19]},
    {"depth_d": 0.4, "panel": "sim:1", "res": [700, 350], "fov_deg": [38, 19]}
  ],
  "camera": {"uri": "sim:", "axis_mm": 35},
  "stage": {"uri": "sim:", "home_on_open": true},
  "eye": {"pupil_radius_mm": 4, "axis_mm": 12.5, "pupil_samples": 11, "retina_res": [700, 350], "retina_fov_deg": [38, 19]},
  "solver": {"preset": "realtime", "method": "fro", "weights": "step", "gazes_deg": [-15, -10, -5, 0, 5, 10, 15]},
  "stream": {"fps": 10, "queue_depth": 2, "retina_res": [350, 175], "gazes_deg": [-10, 0, 10], "focus_d": [0.4, 0.7, 1.0],
             "pupil_samples": 5},
  "calibration_file": "calibration.json",
  "sim": "seed=1",
  "sim_stage_speedup": 4
}
EOF

# OpenMP threads sleep at barriers instead of spinning: frod runs capture, streaming and solver
# threads on few cores, where a spinning thread steals a core the others need (docs/PERFORMANCE.md).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
"$frod" --config "$out/rig.json" --socket "$sock" > "$out/frod.log" 2>&1 &
frod_pid=$!
cleanup() {
  if kill -0 "$frod_pid" 2>/dev/null; then
    ctl shutdown > /dev/null 2>&1 || kill -TERM "$frod_pid" 2>/dev/null
    wait "$frod_pid" 2>/dev/null
  fi
  rm -rf "$sock_dir"
}
trap cleanup EXIT

for _ in $(seq 1 300); do
  ctl status --json > "$out/status_start.json" 2>/dev/null && break
  if ! kill -0 "$frod_pid" 2>/dev/null; then
    echo "frod did not start:" >&2
    cat "$out/frod.log" >&2
    exit 1
  fi
  sleep 0.1
done

# step NAME CMD...: runs a froctl command with --json; its stdout becomes OUT/NAME.json, or its
# stderr OUT/NAME.err when it fails.
step() {
  local name=$1; shift
  local t0; t0=$(date +%s.%N)
  echo "== $name"
  if ctl "$@" --json > "$out/$name.json" 2> "$out/$name.err"; then
    rm -f "$out/$name.err"
    awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN{printf "   done in %.1f s\n", b - a}'
  else
    rm -f "$out/$name.json"
    echo "   FAILED: $(cat "$out/$name.err")"
  fi
}

step calibrate_axis calibrate axis
step calibrate_color calibrate color
step sim_truth request '{"cmd":"sim_truth"}'
step load_scene load-scene builtin:fig4
for m in fro ro lfs blend; do
  step "solve_$m" solve --method "$m" --out "$out/layers" --evaluate --evaluate-pupil-samples "$eval_pupil"
done
step sweep sweep --angles=-5:5:5 --focus 0.4,0.7,1.0 --out "$out/captures"
step show show solution --method fro
# 10 s of streaming: start it with a duration and follow its frames until it ends.
if ctl stream start --duration 10 --json > "$out/stream_start.json" 2> "$out/stream.err"; then
  step stream stream watch
else
  echo "== stream"; echo "   FAILED: $(cat "$out/stream.err")"
fi
ctl status --json > "$out/status_end.json" 2>/dev/null

seconds=$(awk -v a="$t_start" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b - a}')
printf '{"class":"SESSION","started_utc":"%s","seconds":%s,"machine":"%s (%s cores)","rig_id":"sim-system2"}\n' \
  "$started_utc" "$seconds" "$(uname -n)" "$(nproc)" > "$out/session.json"
# frod stops on SIGTERM too, should froctl fail here: the wait below must not hang.
ctl shutdown > /dev/null 2>&1 || kill -TERM "$frod_pid" 2>/dev/null
wait "$frod_pid" 2>/dev/null
"$froctl" report --dir "$out" --json > "$out/report.json" || { echo "report failed" >&2; exit 1; }
echo "bench session written to $out/report.html ($(printf '%.0f' "$seconds") s)"
