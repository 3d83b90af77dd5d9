#!/usr/bin/env bash
# Peer comparison of aplomb's IK cascade with PlaCo, mink and Pink on one OP3 task.
# Builds the peer_task example (release), creates hil-sim/peers/.venv from requirements.txt
# if needed, runs every solver and prints one markdown table. Not part of the test suite.
#
#   hil-sim/peers/run.sh [--runs N]    (N timed 10-iteration runs per peer, default 300)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
runs=300
if [ "${1:-}" = "--runs" ]; then runs=$2; fi
if [ ! -f "$repo/../shared/models/robotis_op3/bench/op3_bench.xml" ]; then
  echo "peers: ../shared/models/robotis_op3 not found next to the repository" >&2
  exit 1
fi
"$here/setup_venv.sh"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-/work/target-peers}
(cd "$repo" && cargo build --quiet --release -p aplomb-ik --example peer_task)
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
ex="$CARGO_TARGET_DIR/release/examples/peer_task"
"$ex" --runs $((runs * 10)) > "$out/aplomb.json"
"$ex" --runs $((runs * 10)) --posture-gain 0.05 > "$out/aplomb_gain0.05.json"
"$ex" --runs $((runs * 10)) --posture-gain 0 > "$out/aplomb_gain0.json"
"$here/.venv/bin/python" "$here/peers.py" "$out/aplomb.json" \
  --aplomb-variant "$out/aplomb_gain0.05.json" --aplomb-variant "$out/aplomb_gain0.json" \
  --runs "$runs" --json "$out/traces.json"
# PEERS_KEEP=DIR keeps the raw JSON (aplomb's outputs and every peer's per-iteration trace)
if [ -n "${PEERS_KEEP:-}" ]; then cp "$out"/*.json "$PEERS_KEEP"/; fi
