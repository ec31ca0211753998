#!/usr/bin/env bash
# Regenerate every table and figure of docs/results.md: the paper's studies (grasp study ...)
# and the tolerance bounds (grasp tolerance), with the release build, into docs/results/.
#   scripts/regenerate-results.sh [OUT]     (default: docs/results)
# Everything is deterministic for the seeds used here except the runtime columns.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/results}
cargo build --release --locked --quiet --bin grasp
grasp=target/release/grasp
# Twelve brackets, as the paper's twelve parts A-L.
brackets=""
for name in angle-with-lip asymmetric-arm clevis-bracket corner-brace curved-arm flange-plate \
    gusset-plate hat-channel l-bracket offset-mass-bracket slotted-bar t-bracket; do
  brackets="$brackets${brackets:+,}examples/parts/$name.json"
done
mkdir -p "$out"
time_of() { local start=$SECONDS; "$@"; echo "  ($((SECONDS - start)) s: $*)" >&2; }
time_of "$grasp" study sensitivity --parts "$brackets" --out "$out/sensitivity" -q
time_of "$grasp" study nominal --parts "$brackets" --out "$out/nominal" -q
time_of "$grasp" study convergence --parts "$brackets" --out "$out/convergence" -q
time_of "$grasp" study adaptive --parts "$brackets" --out "$out/adaptive" -q
time_of "$grasp" study cloud --out "$out/cloud"
# Best-grasp search (issue 15): every example part, 20 seeds, against N = 5000 references
# (cached in the output folder).
time_of "$grasp" study bandits --out "$out/bandits" -q
# Section V-E on the test shapes (flat-edge closure, vertex closure, a thin part) and a bracket,
# with the paper's Fig. 11 parameters: d_C = 0, rho = 4, |Phi| = 5.
for name in rectangle triangle thin-bar l-bracket; do
  time_of "$grasp" tolerance "examples/parts/$name.json" --dc 0 --rho 4 --angles 5 \
    --threshold 0.9 -n 500 --out "$out/tolerance/$name"
done
