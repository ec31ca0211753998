#!/usr/bin/env bash
# Evaluation throughput of this checkout against an earlier revision, side by side in one run on
# the same machine: both release builds of `grasp` run `grasp plan PART -n N --threads 1`
# alternately (so a slow spell of a shared machine hits both), and the script prints each
# part's best M evaluations/s (eta / run.evaluation_ms, sampling included), the ratio, and
# whether the two result.json agree on every grasp (they must: a speed-up changes no outcome).
#
# Usage: scripts/bench-against.sh BASE_REV [RUNS] [N] [PART...]
#   BASE_REV  a git revision (the previous release, say), built in a worktree under target/
#   RUNS      alternations per part (default 5); N perturbations (default 20000)
#   PART      part files (default: flange-plate, l-bracket, curved-arm)
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:?usage: scripts/bench-against.sh BASE_REV [RUNS] [N] [PART...]}
runs=${2:-5}
n=${3:-20000}
shift $(( $# < 3 ? $# : 3 ))
parts=("$@")
if [ ${#parts[@]} -eq 0 ]; then
  parts=(examples/parts/flange-plate.json examples/parts/l-bracket.json examples/parts/curved-arm.json)
fi

base_commit=$(git rev-parse --verify "$base^{commit}")
tree=target/bench-against/$base_commit
if [ ! -x "$tree/target/release/grasp" ]; then
  rm -rf "$tree"
  git worktree prune
  git worktree add --detach "$tree" "$base_commit" >/dev/null
  (cd "$tree" && cargo build --release --quiet --bin grasp)
fi
cargo build --release --quiet --bin grasp
head_bin=target/release/grasp
base_bin=$tree/target/release/grasp

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "base $(git rev-parse --short "$base_commit") against $(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo ' (with uncommitted changes)'), N = $n, one thread, best of $runs alternations"
echo
echo "| part | base M eval/s | this M eval/s | ratio | grasps identical |"
echo "|---|---|---|---|---|"
for part in "${parts[@]}"; do
  name=$(basename "$part" .json)
  for run in $(seq "$runs"); do
    for which in base head; do
      bin=$base_bin
      [ "$which" = head ] && bin=$head_bin
      "$bin" plan "$part" -n "$n" --threads 1 -q --out "$out/$which-$name-$run" >/dev/null
    done
  done
  python3 - "$out" "$name" "$runs" <<'PY'
import json, sys
out, name, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
def rate(which):
    best = 0.0
    for run in range(1, runs + 1):
        r = json.load(open(f"{out}/{which}-{name}-{run}/result.json"))
        best = max(best, r["eta"] / r["run"]["evaluation_ms"] / 1e3)
    return best
def grasps(which):
    return json.load(open(f"{out}/{which}-{name}-1/result.json"))["grasps"]
base, head = rate("base"), rate("head")
same = "yes" if grasps("base") == grasps("head") else "**no**"
print(f"| {name} | {base:.2f} | {head:.2f} | {head / base:.2f}x | {same} |")
PY
done
