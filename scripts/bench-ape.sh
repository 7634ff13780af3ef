#!/usr/bin/env bash
# APE with SE(3) alignment on 100 000 poses: `gaze analyze` against `evo_ape -a` on the
# same TUM files, whole-process wall time, side by side (issue 5's benchmark). Makes a
# temporary virtualenv with evo (scripts/python-venv.sh) and removes it afterwards.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo build --locked --release --quiet
work="$(mktemp -d -t gaze-ape.XXXXXX)"
trap 'rm -rf "$work"' EXIT
python="$(scripts/python-venv.sh "$work/venv")"
"$python" - "$work" <<'PY'
import math, random, sys
random.seed(3)
work = sys.argv[1]
n = 100_000
with open(f"{work}/ref.tum", "w") as r, open(f"{work}/est.tum", "w") as e:
    for i in range(n):
        t = i * 0.005
        x, y, z = 3 * math.sin(0.01 * t), 2 * math.cos(0.013 * t), 0.001 * t
        yaw = 0.02 * t
        qz, qw = math.sin(yaw / 2), math.cos(yaw / 2)
        r.write(f"{t:.6f} {x:.9f} {y:.9f} {z:.9f} 0 0 {qz:.9f} {qw:.9f}\n")
        c, s = math.cos(0.3), math.sin(0.3)
        ex, ey = c * x - s * y + 0.5, s * x + c * y - 0.2
        e.write(f"{t:.6f} {ex + random.gauss(0, 0.01):.9f} {ey + random.gauss(0, 0.01):.9f} "
                f"{z + random.gauss(0, 0.01):.9f} 0 0 {qz:.9f} {qw:.9f}\n")
PY
export HOME="$work" MPLBACKEND=Agg
# Best of three runs each, whole process.
time_it() {
    local best="" start end t
    for _ in 1 2 3; do
        start=$(date +%s.%N); "$@" > "$work/out.txt" 2>&1; end=$(date +%s.%N)
        t=$(echo "$end - $start" | bc)
        if [ -z "$best" ] || [ "$(echo "$t < $best" | bc)" = 1 ]; then best=$t; fi
    done
    echo "$best"
}
gaze_s=$(time_it "$CARGO_TARGET_DIR/release/gaze" analyze --reference "$work/ref.tum" --estimate "$work/est.tum" --align se3)
grep APE "$work/out.txt"
evo_s=$(time_it "$work/venv/bin/evo_ape" tum "$work/ref.tum" "$work/est.tum" -a)
grep -E "rmse" "$work/out.txt"
echo "gaze analyze: ${gaze_s} s; evo_ape -a: ${evo_s} s; ratio $(echo "$evo_s / $gaze_s" | bc -l | cut -c1-6)x"
