"""The pieces of hil-sim's MuJoCo plant, without the controller: geometry, calibration,
settling, contacts and the lock-step reply.

    .venv/bin/python -m pytest -s tests/test_mujoco_plant.py
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from conftest import REPO
from plant import geometry
from plant import run as hil
from plant.mujoco_plant import RAD_PER_PULSE, MujocoPlant, ServoMap

G = 9.81


def brute_margin(polygon: np.ndarray, p: np.ndarray) -> float:
    """Signed distance by a different route: ray-casting parity for inside, and the
    distance to 2000 samples along each edge."""
    inside = False
    n = len(polygon)
    for k in range(n):
        (x1, y1), (x2, y2) = polygon[k], polygon[(k + 1) % n]
        if (y1 > p[1]) != (y2 > p[1]) and p[0] < x1 + (p[1] - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    t = np.linspace(0.0, 1.0, 2000)[:, None]
    samples = np.vstack([polygon[k] + t * (polygon[(k + 1) % n] - polygon[k]) for k in range(n)])
    d = float(np.min(np.linalg.norm(samples - p, axis=1)))
    return d if inside else -d


def test_hull_and_margin_against_a_brute_force_route():
    rng = np.random.default_rng(7)
    for _ in range(30):
        points = rng.uniform(-0.1, 0.1, size=(12, 2))
        hull = geometry.convex_hull(points)
        # counter-clockwise and every point inside or on it
        area = 0.5 * sum(hull[k, 0] * hull[(k + 1) % len(hull), 1] - hull[(k + 1) % len(hull), 0] * hull[k, 1] for k in range(len(hull)))
        assert area > 0.0
        for q in points:
            assert geometry.signed_margin(hull, q) >= -1e-12
        for q in rng.uniform(-0.15, 0.15, size=(10, 2)):
            assert geometry.signed_margin(hull, q) == pytest.approx(brute_margin(hull, q), abs=2e-5)


def test_reduce_points_keeps_the_hull():
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-0.05, 0.05, size=(40, 2)), np.zeros(40), np.ones(40)])
    kept = geometry.reduce_points(points, 16)
    assert len(kept) <= 16
    hull = geometry.convex_hull(points[:, :2])
    if len(hull) <= 16:
        assert np.allclose(geometry.convex_hull(kept[:, :2]), hull)


def test_calibration_round_trip_matches_the_dynamixel_backend_formula():
    # joint = direction · (pulses − zero) · 2π/4096 / gear_ratio  (crates/hal-dynamixel/src/bus.rs)
    s = ServoMap(id=1, joint="j", zero_pulses=2048 + 100, direction=-1.0, gear_ratio=2.0)
    for pulses in (0, 1000, 2148, 4095):
        motor = pulses * RAD_PER_PULSE
        joint = -1.0 * (pulses - 2148) * RAD_PER_PULSE / 2.0
        assert s.joint_of_motor(motor) == pytest.approx(joint, abs=1e-12)
        assert s.motor_of_joint(joint) == pytest.approx(motor, abs=1e-12)


@pytest.fixture(scope="module")
def plant(aplomb_bin, tmp_path_factory):
    folder = tmp_path_factory.mktemp("plant")
    robot = hil.RobotFile.read(REPO / "configs" / "op3.yaml")
    (folder / "robot.yaml").write_text(robot.one_bus_variant(False))
    subprocess.run(
        [str(aplomb_bin), "export", str(folder / "robot.yaml"), "-o", str(folder / "robot.xml"), "--floating-base", "--scene"],
        check=True,
        capture_output=True,
    )
    p = MujocoPlant(folder / "robot.xml", robot.servos, robot.soles, robot.trunk)
    residual = p.settle(0.5)
    return p, residual, robot


def test_settled_at_the_rest_posture_on_both_feet(plant):
    p, residual, robot = plant
    print(f"\n  settle residual {residual * 1e3:.3f} mrad; sag held per joint up to "
          f"{max(abs(v) for v in p.data.ctrl) * 1e3:.1f} mrad")
    assert residual < RAD_PER_PULSE  # below one encoder pulse
    assert len(robot.servos) == 20 and [s.id for s in robot.servos] == list(range(1, 21))
    truth = p.truth()
    assert truth["contacts_per_foot"] == [4, 4]
    assert truth["tilt"] < 1e-3 and truth["height"] == pytest.approx(0.27915, abs=1e-3)
    # the servos hold the robot up: goals raised by a real sag (several mrad in the legs)
    assert max(abs(v) for v in p.data.ctrl) > 0.003


def test_contact_forces_carry_the_weight_and_lie_on_the_soles(plant):
    p, _, _ = plant
    mass = float(p.model.body_mass.sum())
    per = p.contacts_world()
    total = sum(f for channel in per for _, f in channel)
    print(f"\n  normal contact force {total:.3f} N against m·g = {mass * G:.3f} N")
    assert total == pytest.approx(mass * G, rel=0.01)
    # the left and right feet share it (the robot is symmetric up to 0.13 mm of CoM in y)
    left, right = (sum(f for _, f in channel) for channel in per)
    assert left == pytest.approx(right, rel=0.05)
    reply = p.contacts_reply()
    assert {c["channel"] for c in reply} == {0, 1} and all(c["force"] > 0 for c in reply)
    for c in reply:
        # in the foot frame: on the sole plane (z = −0.0305, within the contact penetration),
        # inside the sole box of the export (x −0.0395…0.0875, |y ∓ 0.0125| ≤ 0.039)
        x, y, z = c["position"]
        assert z == pytest.approx(-0.0305, abs=1e-3)
        assert -0.0395 - 1e-4 <= x <= 0.0875 + 1e-4
        centre = 0.0125 if c["channel"] == 0 else -0.0125
        assert abs(y - centre) <= 0.039 + 1e-4


def test_lockstep_step_and_reply(plant):
    p, _, robot = plant
    before = p.outputs()
    # dt = 0 answers the state without stepping
    p.step(0.0, [])
    assert p.outputs() == before
    # hold every servo where it is for 0.1 s: the posture does not move by more than a pulse
    inputs = [
        {"goal_position": s.motor_of_joint(float(p.data.ctrl[p.actuator[k]])), "torque_enabled": True, "profile_velocity": 0.0}
        for k, s in enumerate(robot.servos)
    ]
    for _ in range(10):
        p.step(0.01, inputs)
    after = p.outputs()
    assert max(abs(a["position"] - b["position"]) for a, b in zip(after, before)) < RAD_PER_PULSE
    # the torque reported is the actuator's: the knees carry the weight
    knees = [k for k, s in enumerate(robot.servos) if s.joint.endswith("knee")]
    assert all(abs(after[k]["torque"]) > 0.05 for k in knees)
    # torque off: the servos go limp and the robot starts to fold within half a second (slowly:
    # the straight legs carry their load on the bones, damping and friction hold the rest)
    tilt0, _ = p.trunk_tilt_height()
    limp = [dict(i, torque_enabled=False) for i in inputs]
    for _ in range(50):
        p.step(0.01, limp)
    tilt, _ = p.trunk_tilt_height()
    moved = max(abs(a["position"] - b["position"]) for a, b in zip(p.outputs(), after))
    print(f"\n  torque off 0.5 s: trunk tilt {math.degrees(tilt0):.2f}° → {math.degrees(tilt):.2f}°, joints moved up to {moved:.3f} rad")
    assert moved > 10 * RAD_PER_PULSE and tilt > tilt0 + math.radians(2), (moved, tilt0, tilt)


def test_negative_margin_time_is_on_the_controller_s_clock():
    """The time aplomb's margin stays negative counts a cycle that came late for the time it
    lasted (the timed lock-step steps MuJoCo for it too), and the longest run wins."""
    from plant import report as rep

    ticks = [(0.00, 0.01), (0.01, -0.002), (0.02, -0.001), (0.05, -0.001), (0.06, 0.003), (0.07, -0.004)]
    telemetry = [{"time": t, "margin": m} for t, m in ticks]
    aligned = rep.Aligned(telemetry=telemetry, truth=[{} for _ in ticks])
    assert rep.negative_run(aligned, list(range(len(ticks))), 0.01) == pytest.approx(0.05)
    # a single negative tick is one period
    assert rep.negative_run(aligned, [4, 5], 0.01) == pytest.approx(0.01)
    assert rep.negative_run(aligned, [0, 4], 0.01) == 0.0


def test_the_alignment_pairs_ticks_with_states_through_blind_ticks_and_doubled_writes():
    """Ticks that read nothing (every reply timed out) and writes served back to back do not
    throw the pairing off: it is the monotone path of least mismatch, proven afterwards."""
    from plant import report as rep

    pulse = RAD_PER_PULSE
    # the plant: a joint moving 10 pulses per state; two start-up writes before the first tick
    truth = [{"time": 0.01 * j, "q": {"a": 10 * j * pulse, "b": -3 * j * pulse}} for j in range(40)]
    # the ticks read states 2, 3, 4, then three blind ticks of which only one wrote, then two
    # writes served back to back (a state skipped), then one state per tick
    read = [2, 3, 4, None, None, None, 5, 7, 8, 9, 10, 11]
    telemetry = []
    for k, j in enumerate(read):
        record = {"time": 0.01 * k, "mode": "running"}
        if j is None:
            record.update(q_measured={"a": 0.0, "b": 0.0}, joint_errors={"a": 1, "b": 1})
        else:
            # quantised to whole pulses, as an encoder reads them
            record.update(q_measured={n: round(v / pulse) * pulse for n, v in truth[j]["q"].items()})
        telemetry.append(record)
    aligned = rep.Aligned.of(telemetry, truth)
    pairs = [aligned.index[k] for k, j in enumerate(read) if j is not None]
    assert pairs == [j for j in read if j is not None], aligned.index
    assert aligned.offset == 2
    assert aligned.index == sorted(aligned.index)
