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
def exported(aplomb_bin, tmp_path_factory):
    """configs/op3.yaml with every servo on one bus, exported to MJCF by aplomb."""
    folder = tmp_path_factory.mktemp("plant")
    robot = hil.RobotFile.read(REPO / "configs" / "op3.yaml")
    (folder / "robot.yaml").write_text(robot.one_bus_variant(False))
    subprocess.run(
        [str(aplomb_bin), "export", str(folder / "robot.yaml"), "-o", str(folder / "robot.xml"), "--floating-base", "--scene"],
        check=True,
        capture_output=True,
    )
    return folder / "robot.xml", robot


@pytest.fixture(scope="module")
def plant(exported):
    xml, robot = exported
    p = MujocoPlant(xml, robot.servos, robot.soles, robot.trunk)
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


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def quat_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def test_the_trunk_imu_agrees_with_finite_differences_of_the_trunk_s_pose(exported):
    """imu() from MuJoCo's body accelerations, checked against a second route: the trunk's
    world position and orientation differenced over the integrator's steps."""
    xml, robot = exported
    p = MujocoPlant(xml, robot.servos, robot.soles, robot.trunk)
    p.settle(0.3)
    still = p.imu()
    print(f"\n  settled: specific force {np.round(still['specific_force'], 4)}, angular velocity "
          f"{np.round(still['angular_velocity'], 5)}")
    assert still["specific_force"] == pytest.approx([0.0, 0.0, G], abs=0.05)
    assert np.linalg.norm(still["angular_velocity"]) < 0.01
    assert still["orientation"][0] == pytest.approx(1.0, abs=1e-3)
    # then a free fall, limp and spinning, one integrator step per request. Constraints off
    # (only here): contacts, joint friction and limits are solved iteratively, so a second
    # mj_forward at the same state need not give the acceleration the step used; and the
    # Euler integrator's implicit joint damping off, so that the velocity step is h · qacc.
    # Then the differences of the integrated pose are exactly the accelerations MuJoCo computed.
    import mujoco

    p.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT) | int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    p.data.qvel[3:6] = [0.6, -0.4, 0.3]
    mujoco.mj_forward(p.model, p.data)
    h = p.model.opt.timestep
    limp = [{"goal_position": s.motor_of_joint(0.0), "torque_enabled": False} for s in robot.servos]
    x, q, imu = [], [], []
    for _ in range(150):
        p.step(h, limp)
        x.append(p.data.xpos[p.trunk].copy())
        q.append(p.data.xquat[p.trunk].copy())
        imu.append(p.imu())
    gravity = np.array([0.0, 0.0, -G])
    worst_f = worst_w = 0.0
    for k in range(1, len(x) - 1):
        # semi-implicit Euler: (x[k+1] − 2x[k] + x[k−1]) / h² is the acceleration of state k
        a_fd = (x[k + 1] - 2 * x[k] + x[k - 1]) / h**2
        a_imu = quat_matrix(q[k]) @ np.array(imu[k]["specific_force"]) + gravity
        worst_f = max(worst_f, float(np.linalg.norm(a_fd - a_imu)))
        # the orientation steps by the new (local) angular velocity: q[k] = q[k−1] ⊗ exp(h ω[k] / 2)
        dq = quat_mul(q[k - 1] * np.array([1, -1, -1, -1]), q[k])
        w_fd = 2.0 * np.arctan2(np.linalg.norm(dq[1:]), dq[0]) * (dq[1:] / max(np.linalg.norm(dq[1:]), 1e-15)) / h
        worst_w = max(worst_w, float(np.linalg.norm(w_fd - np.array(imu[k]["angular_velocity"]))))
    peak_w = max(np.linalg.norm(i["angular_velocity"]) for i in imu)
    peak_f = max(np.linalg.norm(i["specific_force"]) for i in imu)
    print(f"  free fall 0.3 s, |ω| up to {peak_w:.2f} rad/s, |specific force| up to {peak_f:.3f} m/s²: worst "
          f"|a_fd − a_imu| {worst_f:.2e} m/s², worst |ω_fd − ω_imu| {worst_w:.2e} rad/s")
    assert peak_w > 0.3, "the trunk did turn"
    # falling, an accelerometer reads (almost) nothing: gravity is in the specific force
    assert peak_f < 0.2 * G
    assert worst_f < 1e-6 * G and worst_w < 1e-6


def test_a_torque_limit_bounds_the_actuator_force(exported):
    xml, robot = exported
    p = MujocoPlant(xml, robot.servos, robot.soles, robot.trunk)
    p.settle(0.3)
    knees = [k for k, s in enumerate(robot.servos) if s.joint.endswith("knee")]
    hold = [{"goal_position": s.motor_of_joint(float(p.data.ctrl[p.actuator[k]])), "torque_enabled": True} for k, s in enumerate(robot.servos)]
    p.step(0.01, hold)
    free = max(abs(float(p.data.actuator_force[p.actuator[k]])) for k in knees)
    bounded = [dict(i, torque_limit=0.2 * free) for i in hold]
    p.step(0.01, bounded)
    capped = max(abs(float(p.data.actuator_force[p.actuator[k]])) for k in knees)
    print(f"\n  knee torque {free:.3f} N·m, bounded to {0.2 * free:.3f}: {capped:.3f}")
    assert capped <= 0.2 * free * (1 + 1e-9) and free > 0.05
    # no limit in the request: the model's own bound again
    p.step(0.01, hold)
    assert all(p.model.actuator_forcelimited[p.actuator[k]] == p.force_limited[k] for k in knees)


def test_the_emulated_opencr_reports_mujoco_s_trunk_as_the_op3_firmware_would(exported):
    """The plant's imu() in a lock-step reply, through the Rust emulator's OpenCR, read back
    with the official SDK: counts in the sensor frame (x and y turned), 16.4 per °/s, 16384
    per g, roll/pitch/yaw in 0.1° — the scaling the ROBOTIS framework undoes."""
    import json

    sdk = pytest.importorskip("dynamixel_sdk")
    from dynamixel_sdk import port_handler

    from conftest import cargo_bin

    xml, robot = exported
    p = MujocoPlant(xml, robot.servos, robot.soles, robot.trunk)
    p.settle(0.2)
    p.data.qvel[3:6] = [0.5, -0.2, 0.1]  # the trunk turning, so that the gyro reads something
    import mujoco

    mujoco.mj_forward(p.model, p.data)
    imu = p.imu()
    binary = cargo_bin("aplomb-dxl-emulator", "aplomb-hal-dynamixel", ("emulator",))
    ids = ",".join(str(s.id) for s in robot.servos)
    process = subprocess.Popen(
        [str(binary), "--bus", ids, "--lockstep", "0.01", "--opencr", "--opencr-powered"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    saved = port_handler.LATENCY_TIMER
    port_handler.LATENCY_TIMER = 100  # a loaded test machine
    try:
        first = json.loads(process.stdout.readline())
        assert first["opencr"] == 200
        initial = json.loads(process.stdout.readline())
        assert initial["dt"] == 0.0
        process.stdin.write(json.dumps({"outputs": p.outputs(), "imu": imu}) + "\n")
        process.stdin.flush()
        port = sdk.PortHandler(first["ports"][0])
        assert port.openPort() and port.setBaudRate(1_000_000)
        packet = sdk.PacketHandler(2.0)
        raw, result, error = packet.readTxRx(port, 200, 32, 18)
        assert result == sdk.COMM_SUCCESS and error == 0
        counts = [int.from_bytes(bytes(raw[k:k + 2]), "little", signed=True) for k in range(0, 18, 2)]
        w, f = imu["angular_velocity"], imu["specific_force"]
        gyro = [-w[0], -w[1], w[2]]
        acc = [-f[0], -f[1], f[2]]
        for k in range(3):
            assert counts[k] == round(math.degrees(gyro[k]) * 16.4)
            assert counts[3 + k] == round(acc[k] / 9.80665 * 16384)
        # the trunk is upright: roll and pitch near 0
        assert all(abs(c) <= 5 for c in counts[6:8]), counts
        port.closePort()
    finally:
        port_handler.LATENCY_TIMER = saved
        process.kill()
        process.wait()
