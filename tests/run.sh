#!/usr/bin/env bash
# Runs every test of aplomb: the Rust workspace (unit, integration and doc tests) and
# hil-sim's Python suite (MuJoCo cross-checks, the official Dynamixel SDK and python-can
# against the emulators). Creates hil-sim's Python environment first when needed.
set -euo pipefail
cd "$(dirname "$0")/.."

hil-sim/setup.sh

echo "== Rust: workspace tests"
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --workspace --no-fail-fast
else
  cargo test --workspace --no-fail-fast
fi
echo "== Rust: doc tests"
cargo test --workspace --doc --quiet

echo "== hil-sim: MuJoCo and independent protocol clients"
hil-sim/.venv/bin/python -m pytest -c hil-sim/pytest.ini --rootdir hil-sim hil-sim
