#!/usr/bin/env bash
# `grasp plan` with the paper's defaults on every bundled example part, on one thread:
# computation time (the planner call, process start excluded), wall time of the whole process,
# and peak memory, as a Markdown table. Usage: scripts/bench-plan.sh [RUNS]
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-5}
cargo build --release --quiet --bin grasp
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "| part | vertices | grasps | evaluations | computation (ms, best of $runs) | M evaluations/s | process wall (ms) | peak RSS (MiB) | Q* |"
echo "|---|---|---|---|---|---|---|---|---|"
for part in examples/parts/*.json; do
  name=$(basename "$part" .json)
  best=""
  wall_best=""
  for _ in $(seq "$runs"); do
    start=$(date +%s%N)
    ./target/release/grasp plan "$part" --threads 1 --out "$out/$name" -q
    end=$(date +%s%N)
    wall=$(( (end - start) / 1000 ))
    ms=$(python3 -c "import json;print(json.load(open('$out/$name/result.json'))['run']['evaluation_ms'])")
    best=$(python3 -c "print(min(float('$ms'), float('${best:-1e18}')))")
    wall_best=$(python3 -c "print(min($wall / 1000, float('${wall_best:-1e18}')))")
  done
  python3 - "$out/$name/result.json" "$name" "$best" "$wall_best" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
name, ms, wall = sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
eta = r["eta"]
print(f"| {name} | {len(r['part']['vertices'])} | {len(r['grasps'])} | {eta} | {ms:.2f} | {eta / ms / 1e3:.2f} | {wall:.1f} | {r['run']['peak_rss_kib'] / 1024:.1f} | {r['q_star']:.2f} |")
PY
done
