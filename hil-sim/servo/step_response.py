#!/usr/bin/env python3
"""Servo step responses: MuJoCo's OP3 against aplomb's simulated servo (hal-sim).

MuJoCo is the truth. The OP3 MJCF is loaded with its base welded (the freejoint removed in a
temporary copy), the timestep set to 1 ms, every actuator held at 0 except the one stepped.
Everything hal-sim needs is read from MuJoCo's compiled model, nothing is typed in:

* actuator: kp = `actuator_gainprm[0]`, torque limit = `actuator_forcerange`, kv = −biasprm[2];
* joint: damping, armature, frictionloss from `dof_*`;
* inertia: the joint's diagonal of the joint-space inertia matrix at qpos0 (`mj_fullM`), of which
  everything above the armature becomes hal-sim's `load_inertia`;
* gravity: `qfrc_bias` of that joint at rest, sampled over ±1.5 rad with the other joints at 0,
  fitted exactly by `a·sin q + b·cos q` (the gravity torque of a rigid subtree about a hinge whose
  ancestors do not move has exactly this form; the fit residual is reported). hal-sim's load is
  then `−(a·sin q + b·cos q)`, evaluated every internal step (`gravity` of the step binary).

What this leaves out, by construction: the other joints are servos, not welds, so they sag and
swing a little while one joint moves; the moving joint's inertia changes with its own angle
through the other links only (not at all for a chain's last hinge); hal-sim models neither.

    python servo/step_response.py [--bin PATH] [--friction mujoco_soft|coulomb]

prints the comparison table (builds the hal-sim binary with cargo when --bin is not given).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import re
import subprocess
import sys

import mujoco
import numpy as np

HIL_SIM = pathlib.Path(__file__).resolve().parent.parent
REPO = HIL_SIM.parent
OP3_MJCF = (REPO / ".." / "shared" / "models" / "robotis_op3" / "op3_nomesh.xml").resolve()
TIMESTEP = 0.001
DURATION = 1.0
STEPS = (0.1, 0.2, 0.5)
# An unloaded joint (vertical axis: no gravity torque); two whose load grows from ≈ 0 with the
# angle (the leg hangs at qpos0); one loaded from the start (the arm is held out sideways at 0).
JOINTS = ("head_pan", "l_knee", "l_hip_pitch", "l_sho_roll")


def load_welded(path: pathlib.Path = OP3_MJCF, timestep: float = TIMESTEP) -> mujoco.MjModel:
    """The MJCF with its base welded to the world (freejoint removed) and the given timestep."""
    text = path.read_text()
    welded, count = re.subn(r"<freejoint\s*/>", "", text, count=1)
    if count != 1:
        raise ValueError(f"{path}: no <freejoint/> to remove")
    # Mesh-free model: no asset paths to resolve, so loading from a string is enough.
    model = mujoco.MjModel.from_xml_string(welded)
    model.opt.timestep = timestep
    return model


def actuator_of(model: mujoco.MjModel, joint: str) -> int:
    jid = model.joint(joint).id
    for a in range(model.nu):
        if model.actuator_trnid[a, 0] == jid:
            return a
    raise ValueError(f"no actuator drives joint {joint}")


@dataclasses.dataclass
class JointLoad:
    """What hal-sim needs to know about one joint, read from MuJoCo."""

    servo: dict  # hal-sim ServoParams fields
    gravity_sin: float  # hal-sim load = gravity_sin·sin q + gravity_cos·cos q (N·m)
    gravity_cos: float
    fit_residual: float  # max |qfrc_bias − fit| over the samples (N·m)


def joint_load(model: mujoco.MjModel, joint: str) -> JointLoad:
    jid = model.joint(joint).id
    dof = model.jnt_dofadr[jid]
    qadr = model.jnt_qposadr[jid]
    a = actuator_of(model, joint)
    data = mujoco.MjData(model)
    # Joint-space inertia at qpos0.
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inertia = full[dof, dof]
    # Gravity torque (qfrc_bias at rest) against the joint angle, others at 0.
    angles = np.linspace(-1.5, 1.5, 31)
    bias = []
    for q in angles:
        data.qpos[:] = 0.0
        data.qvel[:] = 0.0
        data.qpos[qadr] = q
        mujoco.mj_forward(model, data)
        bias.append(data.qfrc_bias[dof])
    basis = np.c_[np.sin(angles), np.cos(angles)]
    coef, *_ = np.linalg.lstsq(basis, np.array(bias), rcond=None)
    residual = float(np.max(np.abs(basis @ coef - bias)))
    lo, hi = model.actuator_forcerange[a]
    if model.actuator_forcelimited[a] and lo != -hi:
        raise ValueError(f"{joint}: asymmetric forcerange {lo}..{hi}")
    servo = {
        "kp": float(model.actuator_gainprm[a, 0]),
        "kv": float(-model.actuator_biasprm[a, 2]),
        "torque_max": float(hi) if model.actuator_forcelimited[a] else 1e9,
        "damping": float(model.dof_damping[dof]),
        "armature": float(model.dof_armature[dof]),
        "load_inertia": float(inertia - model.dof_armature[dof]),
        "frictionloss": float(model.dof_frictionloss[dof]),
    }
    return JointLoad(servo, -float(coef[0]), -float(coef[1]), residual)


def mujoco_step(model: mujoco.MjModel, joint: str, target: float, duration: float = DURATION):
    """Steps `joint`'s actuator 0 → target from rest at qpos0; returns (t, q, torque) per step."""
    data = mujoco.MjData(model)
    a = actuator_of(model, joint)
    qadr = model.jnt_qposadr[model.joint(joint).id]
    data.ctrl[a] = target
    n = int(round(duration / model.opt.timestep))
    t, q, tau = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        mujoco.mj_step(model, data)
        t[k], q[k], tau[k] = data.time, data.qpos[qadr], data.actuator_force[a]
    return t, q, tau


def hal_sim_step(binary: pathlib.Path, load: JointLoad, target: float, friction: str,
                 duration: float = DURATION, timestep: float = TIMESTEP):
    """Runs aplomb-hal-sim-step; returns (t, q, torque) per tick (q exact, not quantised)."""
    servo = dict(load.servo)
    servo["friction"] = {"model": "coulomb"} if friction == "coulomb" else {
        "model": "mujoco_soft", "impedance": 0.9, "impedance_max": 0.95, "time_constant": 0.02}
    request = {
        "servo": servo,
        "sim": {"timestep": timestep},
        "initial_position": 0.0,
        "target": target,
        "duration": duration,
        "tick": timestep,
        "gravity": {"sin": load.gravity_sin, "cos": load.gravity_cos},
    }
    done = subprocess.run([str(binary)], input=json.dumps(request), capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{binary} failed ({done.returncode}): {done.stderr.strip()}")
    reply = json.loads(done.stdout)
    return np.array(reply["t"]), np.array(reply["position"]), np.array(reply["torque"])


def crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y reaches `level`, linearly interpolated between samples (y starts below)."""
    k = int(np.argmax(y >= level))
    if y[k] < level:
        return float("nan")
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


@dataclasses.dataclass
class Metrics:
    rise: float  # 10–90 % rise time in s
    overshoot: float  # (max − target) / step, in %
    sse: float  # target − final position, in rad
    saturated: float  # time at the torque limit, in s


def metrics(t, q, tau, target: float, torque_max: float) -> Metrics:
    y = q / target
    rise = crossing(t, y, 0.9) - crossing(t, y, 0.1)
    dt = t[1] - t[0]
    return Metrics(rise, (q.max() - target) / target * 100.0, target - q[-1],
                   float(np.sum(np.abs(tau) >= torque_max * (1 - 1e-9)) * dt))


@dataclasses.dataclass
class Case:
    joint: str
    target: float
    load: JointLoad
    mujoco: Metrics
    sim: Metrics
    rms_percent: float  # RMS(q_mujoco − q_sim) / step, in %


def run_cases(binary: pathlib.Path, friction: str = "mujoco_soft", joints=JOINTS, steps=STEPS):
    model = load_welded()
    cases = []
    for joint in joints:
        load = joint_load(model, joint)
        for target in steps:
            tm, qm, taum = mujoco_step(model, joint, target)
            ts, qs, taus = hal_sim_step(binary, load, target, friction)
            if len(ts) != len(tm) or np.max(np.abs(ts - tm)) > 1e-9:
                raise RuntimeError(f"{joint}: time bases differ (MuJoCo {len(tm)}, hal-sim {len(ts)})")
            tmax = load.servo["torque_max"]
            rms = float(np.sqrt(np.mean((qm - qs) ** 2)) / target * 100.0)
            cases.append(Case(joint, target, load, metrics(tm, qm, taum, target, tmax),
                              metrics(ts, qs, taus, target, tmax), rms))
    return cases


def table(cases, friction: str) -> str:
    head = (f"hal-sim ({friction} friction) vs MuJoCo {mujoco.__version__}, OP3 base welded, "
            f"dt {TIMESTEP * 1e3:g} ms, {DURATION:g} s\n"
            f"{'case':<18} {'load(0) N·m':>11} {'I kg·m²':>8} | "
            f"{'MuJoCo rise ms':>14} {'os %':>6} {'sse mrad':>8} {'sat ms':>6} | "
            f"{'sim rise ms':>11} {'os %':>6} {'sse mrad':>8} {'sat ms':>6} | {'RMS %':>6}")
    rows = [head, "-" * len(head.splitlines()[-1])]
    for c in cases:
        m, s = c.mujoco, c.sim
        inertia = c.load.servo["armature"] + c.load.servo["load_inertia"]
        rows.append(
            f"{c.joint + ' 0→' + format(c.target, 'g'):<18} {c.load.gravity_cos:>11.4f} {inertia:>8.5f} | "
            f"{m.rise * 1e3:>14.1f} {m.overshoot:>6.2f} {m.sse * 1e3:>8.2f} {m.saturated * 1e3:>6.0f} | "
            f"{s.rise * 1e3:>11.1f} {s.overshoot:>6.2f} {s.sse * 1e3:>8.2f} {s.saturated * 1e3:>6.0f} | "
            f"{c.rms_percent:>6.3f}")
    return "\n".join(rows)


def build_binary() -> pathlib.Path:
    subprocess.run(["cargo", "build", "--quiet", "-p", "aplomb-hal-sim", "--bin", "aplomb-hal-sim-step"],
                   cwd=REPO, check=True)
    return pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target")) / "debug" / "aplomb-hal-sim-step"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bin", type=pathlib.Path, help="aplomb-hal-sim-step (default: cargo build)")
    parser.add_argument("--friction", choices=("mujoco_soft", "coulomb"), default="mujoco_soft")
    args = parser.parse_args()
    if not OP3_MJCF.exists():
        print(f"skipped: {OP3_MJCF} not found (../shared is absent)")
        return 0
    binary = args.bin or build_binary()
    print(table(run_cases(binary, args.friction), args.friction))
    return 0


if __name__ == "__main__":
    sys.exit(main())
