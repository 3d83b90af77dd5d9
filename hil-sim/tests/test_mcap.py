"""The MCAP telemetry read back with the `mcap` package (PyPI), an independent reader of the
format: the simulated demo run (`aplomb demo`, written by `write_report_for`), a failing
regression case (`aplomb regress`, the same writer) and a real-time pose session (`aplomb pose --backend sim`,
written by `run_to_folder`'s telemetry thread). Each file
has the documented channels with Foxglove's well-known schemas, one message per tick on each,
log time = the tick's time; and the body transforms, composed from the root, put each effector
where the JSON lines say the controller measured it.

    hil-sim/.venv/bin/python -m pytest -c hil-sim/pytest.ini --rootdir hil-sim -s hil-sim/tests/test_mcap.py
"""

from __future__ import annotations

import json
import pathlib
import re
import subprocess
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from conftest import REPO
from pose_rig import PoseServer

TOPICS = {
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/joints/measured": "aplomb.JointPositions",
    "/joints/commanded": "aplomb.JointPositions",
    "/joints/solved": "aplomb.JointPositions",
    "/margin": "aplomb.Balance",
    "/reach_error": "aplomb.ReachErrors",
    "/events": "aplomb.Events",
}


def effector_points(robot: pathlib.Path) -> dict[str, tuple[str, list[float]]]:
    """Each effector's body and point in it, read from the robot file's `effectors:` block (one
    flow mapping per line, as configs/op3.yaml writes them)."""
    points = {}
    pattern = re.compile(r"^\s+(\w+): \{body: (\w+), position: \[([^\]]*)\]\}")
    block = robot.read_text().split("\neffectors:\n", 1)[1]
    for line in block.splitlines():
        if line and not line.startswith(" "):
            break
        m = pattern.match(line)
        if m:
            points[m[1]] = (m[2], [float(x) for x in m[3].split(",")])
    return points


EFFECTORS = effector_points(REPO / "configs" / "op3.yaml")


def quat_matrix(q: dict) -> np.ndarray:
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def world_pose(transforms: list[dict], frame: str) -> tuple[np.ndarray, np.ndarray]:
    by_child = {t["child_frame_id"]: t for t in transforms}
    chain = []
    while frame != "world":
        t = by_child[frame]
        chain.append(t)
        frame = t["parent_frame_id"]
    rotation, position = np.eye(3), np.zeros(3)
    for t in reversed(chain):
        tr = t["translation"]
        position = position + rotation @ np.array([tr["x"], tr["y"], tr["z"]])
        rotation = rotation @ quat_matrix(t["rotation"])
    return rotation, position


def check(folder: pathlib.Path) -> dict:
    records = [json.loads(line) for line in (folder / "telemetry.jsonl").read_text().splitlines()]
    times = [round(r["time"] * 1e9) for r in records]
    counts = {topic: 0 for topic in TOPICS}
    log_times = {topic: [] for topic in TOPICS}
    worst = 0.0
    with open(folder / "telemetry.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(TOPICS), sorted(channels)
        for topic, schema in TOPICS.items():
            channel = channels[topic]
            assert channel.message_encoding == "json", channel
            assert summary.schemas[channel.schema_id].name == schema
            assert summary.schemas[channel.schema_id].encoding == "jsonschema"
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            log_times[channel.topic].append(message.log_time)
            if channel.topic == "/tf":
                body = json.loads(message.data)
                k = len(log_times["/tf"]) - 1
                record = records[k]
                if record["mode"] == "running" and k % 50 == 0:
                    for name, (frame, point) in EFFECTORS.items():
                        rotation, position = world_pose(body["transforms"], frame)
                        at = position + rotation @ np.array(point)
                        worst = max(worst, float(np.linalg.norm(at - np.array(record["effectors"][name]))))
    for topic in TOPICS:
        assert counts[topic] == len(records), (topic, counts[topic], len(records))
        assert log_times[topic] == times, topic
    assert worst < 1e-6, f"an effector from /tf is {worst * 1e3:.4f} mm from the telemetry's"
    return {"records": len(records), "channels": sorted(TOPICS), "effector_from_tf_worst_m": worst,
            "bytes": (folder / "telemetry.mcap").stat().st_size}


def test_the_simulated_runs_mcap_reads_back(aplomb_bin, tmp_path):
    folder = tmp_path / "demo"
    subprocess.run([str(aplomb_bin), "demo", "--report", str(folder)], cwd=REPO, check=True, capture_output=True)
    figures = check(folder)
    print(f"\ndemo: {figures}")


def test_a_pose_sessions_mcap_reads_back(aplomb_bin, tmp_path):
    server = PoseServer(aplomb_bin, tmp_path / "session")
    time.sleep(1.0)
    assert server.stop() == 0
    figures = check(server.report)
    print(f"\npose session: {figures}")


def test_a_regression_cases_mcap_reads_back(aplomb_bin, tmp_path):
    # tests/scenarios holds failing cases on purpose: the batch exits non-zero, and a failing
    # case keeps its report folder (the passing ones keep nothing)
    done = subprocess.run([str(aplomb_bin), "regress", "tests/scenarios", "--json", str(tmp_path / "all.json"),
                           "--junit", str(tmp_path / "all.xml"), "--cases", str(tmp_path / "cases")],
                          cwd=REPO, capture_output=True)
    assert done.returncode == 1, done.stderr.decode()
    assert not (tmp_path / "cases" / "stand.yaml").exists()
    figures = check(tmp_path / "cases" / "reach-too-far.yaml")
    print(f"\nregression case: {figures}")
