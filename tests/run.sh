#!/usr/bin/env bash
# Runs every test of aplomb: the Rust workspace (unit, integration and doc tests) and
# hil-sim's Python suite (MuJoCo cross-checks, the official Dynamixel SDK and python-can
# against the emulators). Creates hil-sim's Python environment first when needed.
set -euo pipefail
cd "$(dirname "$0")/.."

hil-sim/setup.sh
# the pose page's browser test drives Debian's Chromium (never a downloaded browser build)
if ! command -v chromium >/dev/null 2>&1; then
  echo "== installing Debian's chromium for hil-sim/tests/test_pose_page.py"
  if [ "$(id -u)" -eq 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
  else
    sudo -n apt-get update -qq && sudo -n env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
  fi
fi

echo "== Rust: workspace tests"
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --workspace --no-fail-fast --config-file tests/nextest.toml
else
  cargo test --workspace --no-fail-fast
fi
echo "== Rust: doc tests"
cargo test --workspace --doc --quiet

echo "== hil-sim: MuJoCo, independent protocol clients, MCAP reader, the pose page in Chromium"
hil-sim/.venv/bin/python -m pytest -c hil-sim/pytest.ini --rootdir hil-sim hil-sim

# the figures of the pose page's browser test (frame rate, drag → servo command latency) and
# where its screenshots are
pose_page="${HILSIM_REPORTS:-reports}/pose_page"
if [ -f "$pose_page/figures.json" ]; then
  echo "== the pose page in Chromium: screenshots $pose_page/desktop.png and $pose_page/phone.png"
  cat "$pose_page/figures.json"
fi
