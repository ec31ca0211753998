#!/usr/bin/env bash
# The sync / async / backup comparison of `grasp bench cluster` on worker containers: starts N
# worker containers of deploy/docker-compose.yml (one thread each), runs the benchmark from the
# host against their addresses on the compose network for 1, 2, ... N of them, and tears the
# deployment down again. Writes bench.csv and speedup.svg (rows marked "remote").
#   deploy/bench-compose.sh [PART] [N] [OUT] [SHARD_SIZE]
#   defaults: examples/parts/l-bracket.json, 4, grasp-out/bench-compose, 25
set -euo pipefail
cd "$(dirname "$0")/.."
part=${1:-examples/parts/l-bracket.json}
workers=${2:-4}
out=${3:-grasp-out/bench-compose}
shard_size=${4:-25}
project=grasp-bench-$$
export GRASP_IMAGE=${GRASP_IMAGE:-grasp:local}
if ! docker image inspect "$GRASP_IMAGE" >/dev/null 2>&1; then
  deploy/build-image.sh "$GRASP_IMAGE"
fi
cargo build --release --locked --quiet --bin grasp
compose() { docker-compose -p "$project" -f deploy/docker-compose.yml "$@"; }
trap 'compose down --timeout 2 >/dev/null 2>&1 || true' EXIT
compose up -d --scale "worker=$workers" worker >/dev/null
ids=$(docker ps -q --filter "label=com.docker.compose.project=$project" \
  --filter label=com.docker.compose.service=worker)
for _ in $(seq 120); do
  healthy=$(for id in $ids; do docker inspect --format '{{.State.Health.Status}}' "$id"; done | grep -c '^healthy$' || true)
  [ "$healthy" -eq "$workers" ] && break
  sleep 0.5
done
[ "$healthy" -eq "$workers" ] || { echo "workers not healthy" >&2; exit 1; }
addresses=$(for id in $ids; do
  docker inspect --format '{{range .NetworkSettings.Networks}}{{.IPAddress}}{{end}}:50051' "$id"
done | paste -sd, -)
counts=$(seq -s, 1 "$workers")
target/release/grasp bench cluster "$part" --workers "$addresses" --local-workers "$counts" \
  --shard-size "$shard_size" --emulate-nodes 0 --out "$out"
