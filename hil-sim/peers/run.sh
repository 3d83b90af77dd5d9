#!/usr/bin/env bash
# Peer comparison of aplomb's IK cascade with PlaCo, mink and Pink on one OP3 task, and of
# one whole Controller::tick with one PlaCo iteration. Builds the peer_task example and the
# tick bench (release), creates hil-sim/peers/.venv from requirements.txt if needed, then
# peers.py times every solver and the tick in interleaved rounds and prints one markdown
# table and the ratios with their spread. Not part of the test suite.
#
#   hil-sim/peers/run.sh [--rounds R] [--runs N] [--ticks N]
#     R rounds (default 7); per round N timed 10-iteration runs per peer (default 100,
#     aplomb 10 N) and N ticks of the tick bench (default 5000)
#
# Binaries go to $CARGO_TARGET_DIR, else the workspace's target/.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
if [ ! -f "$repo/../shared/models/robotis_op3/bench/op3_bench.xml" ]; then
  echo "peers: ../shared/models/robotis_op3 not found next to the repository" >&2
  exit 1
fi
"$here/setup_venv.sh"
cd "$repo"
# built once in the open (errors show), then asked for the executables' paths
cargo build --quiet --release -p aplomb-ik --example peer_task
cargo bench --quiet -p aplomb-runtime --bench tick --no-run
ex=$(cargo build --quiet --release -p aplomb-ik --example peer_task --message-format=json |
  sed -n 's/.*"executable":"\([^"]*peer_task[^"]*\)".*/\1/p' | tail -n 1)
tick=$(cargo bench --quiet -p aplomb-runtime --bench tick --no-run --message-format=json 2>/dev/null |
  sed -n 's/.*"executable":"\([^"]*tick[^"]*\)".*/\1/p' | tail -n 1)
[ -n "$ex" ] && [ -n "$tick" ] || { echo "peers: peer_task or the tick bench not built" >&2; exit 1; }
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
"$here/.venv/bin/python" "$here/peers.py" "$ex" --tick "$tick" --json "$out/traces.json" "$@"
# PEERS_KEEP=DIR keeps the raw JSON (every solver's trace and every round's times)
if [ -n "${PEERS_KEEP:-}" ]; then cp "$out"/*.json "$PEERS_KEEP"/; fi
