"""The README's posing example as a new user runs it: the shipped pose set copied to
poses/op3.yaml, `aplomb pose configs/op3.yaml --backend sim` without `--poses` (the server
finds the robot's own file), `play wave` moves the left arm through the sequence and ends at
`rest`, and `save` merges a pose into that file with the comments kept. Then the SO-ARM100 in
the same folder: it starts (its pose file is its own, poses/so_arm100.yaml, not the OP3's)
and its `save` leaves the OP3's file as it was.

    hil-sim/.venv/bin/python -m pytest -c hil-sim/pytest.ini --rootdir hil-sim -s hil-sim/tests/test_pose_files.py
"""

from __future__ import annotations

import shutil
import time

from conftest import REPO
from pose_rig import PoseServer

SHIPPED = REPO / "configs" / "poses" / "op3.yaml"


def test_play_wave_from_the_readmes_pose_set_and_a_pose_file_per_robot(aplomb_bin, tmp_path):
    (tmp_path / "poses").mkdir()
    shutil.copy(SHIPPED, tmp_path / "poses" / "op3.yaml")
    op3 = PoseServer(aplomb_bin, tmp_path, robot=REPO / "configs" / "op3.yaml", default_poses="op3")
    try:
        assert "poses/op3.yaml" in op3.log_path.read_text(), op3.log_path.read_text()
        reply = op3.lines.request({"op": "play", "sequence": "wave"})
        assert reply["ok"], reply
        elbow = []
        started = time.monotonic()
        while time.monotonic() - started < 15:
            status = op3.status()
            elbow.append(status["posture"]["l_el"])
            if status["playing"] is None and time.monotonic() - started > 0.5:
                break
            time.sleep(0.03)
        assert status["playing"] is None, "the sequence did not end"
        # wave_up 0.5 rad, then wave_in 0.9, wave_out 0.2, wave_in 0.9, wave_out 0.2, rest 0: the
        # elbow's reference goes in, out, in again and ends at rest
        def first(after: int, test) -> int:
            return next((k for k in range(after, len(elbow)) if test(elbow[k])), -1)

        bent = first(0, lambda q: q > 0.85)
        opened = first(bent, lambda q: q < 0.25) if bent >= 0 else -1
        bent_again = first(opened, lambda q: q > 0.85) if opened >= 0 else -1
        print(f"\nplay wave: {len(elbow)} samples of the elbow's reference: in at {bent}, out at {opened}, "
              f"in again at {bent_again}, ended at {elbow[-1]:.4f} rad")
        assert bent_again > opened > bent >= 0, elbow
        assert abs(elbow[-1]) < 1e-6, elbow[-1]

        reply = op3.lines.request({"op": "save", "name": "after_wave"})
        assert reply["ok"], reply
        text = op3.poses.read_text()
        assert "  after_wave: {" in text and "wave:" in text, text
        assert text.startswith(SHIPPED.read_text().split("\n", 1)[0]), "the shipped comments were lost"
    finally:
        assert op3.stop() == 0, op3.log_path.read_text()
    op3_text = op3.poses.read_text()

    arm = PoseServer(aplomb_bin, tmp_path, robot=REPO / "configs" / "so_arm100.yaml", default_poses="so_arm100")
    try:
        assert "poses/so_arm100.yaml" in arm.log_path.read_text(), arm.log_path.read_text()
        reply = arm.lines.request({"op": "save", "name": "first"})
        assert reply["ok"], reply
    finally:
        assert arm.stop() == 0, arm.log_path.read_text()
    assert "  first: {" in arm.poses.read_text()
    assert op3.poses.read_text() == op3_text, "the arm's save touched the OP3's pose file"
