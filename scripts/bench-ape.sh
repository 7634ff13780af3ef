#!/usr/bin/env bash
# APE and RPE with SE(3) alignment on 100 000 poses: `gaze analyze` against evo on the same
# TUM files, whole-process wall time, best of three runs each (issue 5's benchmark).
#
# What each side computes, so that the comparison is like for like: one `gaze analyze
# --align se3` computes APE *and* RPE (translation, 1 frame apart) in one process; evo
# needs two processes, `evo_ape -a` (APE only) and `evo_rpe -a --delta 1 --delta_unit f`
# (RPE only), each starting Python and importing numpy, scipy and matplotlib. Reported:
#   - gaze analyze (APE + RPE), and evo_ape + evo_rpe (APE + RPE): the like-for-like ratio;
#   - evo_ape alone (APE only, against gaze's APE + RPE) — the ratio this script used to
#     print, kept for comparison;
#   - each tool's fixed cost, the same commands on the first 10 poses (start-up, imports,
#     file handling), and the ratio of what is left: the work on 100 000 poses.
# Makes a temporary virtualenv with evo (scripts/python-venv.sh) and removes it afterwards;
# GAZE_PYTHON=/path/to/venv/bin/python reuses one that has evo 1.38.1 instead, and
# GAZE_BENCH_GAZE=/path/to/gaze times that binary instead of building the release one.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
gaze="${GAZE_BENCH_GAZE:-}"
if [ -z "$gaze" ]; then
    cargo build --locked --release --quiet
    gaze="$CARGO_TARGET_DIR/release/gaze"
fi
work="$(mktemp -d -t gaze-ape.XXXXXX)"
trap 'rm -rf "$work"' EXIT
if [ -n "${GAZE_PYTHON:-}" ]; then
    python="$GAZE_PYTHON"
else
    python="$(scripts/python-venv.sh "$work/venv")"
fi
bin="$(dirname "$python")"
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
head -n 10 "$work/ref.tum" > "$work/ref10.tum"
head -n 10 "$work/est.tum" > "$work/est10.tum"
export HOME="$work" MPLBACKEND=Agg
# Best of three runs, whole process, seconds; the last run's output is in $work/out.txt.
time_it() {
    local best="" start end t
    for _ in 1 2 3; do
        start=$(date +%s.%N); "$@" > "$work/out.txt" 2>&1; end=$(date +%s.%N)
        t=$(echo "$end - $start" | bc)
        if [ -z "$best" ] || [ "$(echo "$t < $best" | bc)" = 1 ]; then best=$t; fi
    done
    echo "$best"
}
ratio() { printf '%.1f' "$(echo "($1) / ($2)" | bc -l)"; }
s3() { printf '%.3f' "$(echo "$1" | bc -l)"; }
gaze_cmd() { "$gaze" analyze --reference "$1" --estimate "$2" --align se3; }
ape_cmd() { "$bin/evo_ape" tum "$1" "$2" -a; }
rpe_cmd() { "$bin/evo_rpe" tum "$1" "$2" -a --delta 1 --delta_unit f; }

gaze_s=$(time_it gaze_cmd "$work/ref.tum" "$work/est.tum")
grep -E "^(APE|RPE)" "$work/out.txt" | sed 's/^/gaze analyze: /'
ape_s=$(time_it ape_cmd "$work/ref.tum" "$work/est.tum")
grep -E "rmse" "$work/out.txt" | sed 's/^/evo_ape (APE): /'
rpe_s=$(time_it rpe_cmd "$work/ref.tum" "$work/est.tum")
grep -E "rmse" "$work/out.txt" | sed 's/^/evo_rpe (RPE): /'
gaze0_s=$(time_it gaze_cmd "$work/ref10.tum" "$work/est10.tum")
ape0_s=$(time_it ape_cmd "$work/ref10.tum" "$work/est10.tum")
rpe0_s=$(time_it rpe_cmd "$work/ref10.tum" "$work/est10.tum")
evo_s=$(echo "$ape_s + $rpe_s" | bc)
evo0_s=$(echo "$ape0_s + $rpe0_s" | bc)
echo "best of 3, whole process, 100 000 poses:"
echo "  gaze analyze (APE + RPE, one process): $(s3 "$gaze_s") s"
echo "  evo_ape + evo_rpe (APE + RPE, two Python processes): $(s3 "$evo_s") s" \
     "($(s3 "$ape_s") + $(s3 "$rpe_s")); ratio $(ratio "$evo_s" "$gaze_s")x  <- like for like"
echo "  evo_ape alone (APE only, against gaze's APE + RPE): $(s3 "$ape_s") s; ratio $(ratio "$ape_s" "$gaze_s")x"
echo "fixed cost (the same commands on 10 poses: start-up, imports, files):"
echo "  gaze analyze $(s3 "$gaze0_s") s; evo_ape + evo_rpe $(s3 "$evo0_s") s ($(s3 "$ape0_s") + $(s3 "$rpe0_s"))"
echo "the work on 100 000 poses (total minus fixed cost): gaze $(s3 "$gaze_s - $gaze0_s") s," \
     "evo_ape + evo_rpe $(s3 "$evo_s - $evo0_s") s; ratio $(ratio "$evo_s - $evo0_s" "$gaze_s - $gaze0_s")x"
