#!/usr/bin/env bash
# The sweep benchmark (issue 16): the same sweep — experiments/rail.toml with the model front
# end, 10 seeds, gaze off and on, no images: 20 runs — with 1 worker and with 2, three rounds each, alternating; the
# throughput (runs a minute, each run's simulation, recording and analysis in its own
# process), the ratio of 2 workers to 1 (target ≥ 1.7 on a 2-core machine), and the largest
# peak RSS of one run's process (target < 150 MB). A release build; run it on a quiet
# machine: anything else running takes cores from the pool.
#
# Twice: free (the sweep may use every core; a sweep's run records inline, on its loop's
# thread, so each run uses one core), and pinned, the sweep held to as many cores as it has
# workers (`taskset -c 0`, `-c 0,1`), the pool's own scaling, core for core.
#
# Usage: scripts/bench-sweep.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
cargo build --locked --release --quiet
# A copy: a build during the benchmark must not change the binary the workers start.
work="$(mktemp -d -t gaze-bench-sweep.XXXXXX)"
trap 'rm -rf "$work"' EXIT
cp "$CARGO_TARGET_DIR/release/gaze" "$work/gaze"
rounds="${1:-3}"
cat > "$work/bench.toml" <<TOML
[sweep]
name = "bench"
experiment = "$PWD/experiments/rail.toml"
seeds = { from = 1, count = 10 }
gaze = ["off", "on"]
[sweep.grid]
"tracker.front_end" = ["model"]
TOML
for mode in free pinned; do
    echo "$mode: workers  round  runs  wall s   runs/min  peak RSS MB"
    : > "$work/rows"
    for round in $(seq "$rounds"); do
        for workers in 1 2; do
            rm -rf "$work/out"
            pin=()
            if [[ $mode == pinned ]]; then
                pin=(taskset -c "$(seq -s, 0 $((workers - 1)))")
            fi
            "${pin[@]}" "$work/gaze" sweep "$work/bench.toml" --out "$work/out" \
                --workers "$workers" --json 2> "$work/log" > "$work/doc.json" \
                || { cat "$work/log" >&2; exit 1; }
            python3 - "$work/doc.json" "$workers" "$round" >> "$work/rows" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
assert d["ok"] == d["tasks"] == d["ran"], d
print(sys.argv[2], sys.argv[3], d["ran"], d["wall_time_s"], d["peak_rss_per_run_mb"])
PY
            tail -1 "$work/rows" | awk '{printf "%15d  %5d  %4d  %6.2f  %9.1f  %11.1f\n", $1, $2, $3, $4, 60*$3/$4, $5}'
        done
    done
    python3 - "$work/rows" "$mode" <<'PY'
import sys, statistics
rows = [l.split() for l in open(sys.argv[1])]
rate = {w: [int(r[2]) / float(r[3]) for r in rows if r[0] == w] for w in ("1", "2")}
one, two = statistics.median(rate["1"]), statistics.median(rate["2"])
rss = max(float(r[4]) for r in rows)
print(f"{sys.argv[2]} median: 1 worker {60 * one:.1f} runs/min, 2 workers {60 * two:.1f} runs/min: "
      f"{two / one:.2f}x (target >= 1.7); peak RSS of one run {rss:.1f} MB (target < 150)")
PY
done
