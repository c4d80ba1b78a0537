#!/usr/bin/env bash
# The main job: builds fro and runs a simulated bench session, writing its report under out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake -S . -B build -G Ninja > build.configure.log 2>&1 || { cat build.configure.log; exit 1; }
cmake --build build -j "$(nproc)"
out=${FRO_OUT:-out/session-$(date +%Y%m%d-%H%M%S)}
mkdir -p "$out"
if [ -x build/bin/froctl ] && [ -x build/bin/frod ] && [ -f scripts/session.sh ]; then
  exec bash scripts/session.sh "$out"
fi
# Until the daemon runs a whole session: the most complete thing there is.
build/bin/fro pupil-swim --json --map "$out/pupil_swim_map.png" > "$out/pupil_swim.json"
build/bin/fro pupil-swim --fov-deg 90x45 --res 3600x1800 --gaze-deg 22.5 --json > "$out/pupil_swim_wide.json"
echo "bench session written to $out"
cat "$out/pupil_swim.json"
