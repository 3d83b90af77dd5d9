"""The kinematics set of a balance-and-reach tick on the ROBOTIS OP3, timed in one run for
aplomb, MuJoCo and Pinocchio, printed as one markdown table.

The set: forward kinematics, the centre of mass, three body Jacobians (linear and angular,
world frame, at the body origins of ``l_el_link``, ``r_el_link``, ``l_ank_roll_link``) and
the centre-of-mass Jacobian.

- aplomb: ``forward_kinematics`` + ``center_of_mass`` + 3 × ``body_jacobian`` +
  ``com_jacobian`` on ``op3_nomesh.xml`` (the freejoint is not a joint of aplomb's model:
  the root is fixed, nq = 20), timed inside the release binary of
  ``hil-sim/peers/aplomb_kinematics`` (no Python in the loop).
- MuJoCo: ``mj_kinematics`` + ``mj_comPos`` + 3 × ``mj_jacBody`` + ``mj_jacSubtreeCom`` (of
  the robot's root body) on ``op3_nomesh.xml`` as it is (free base, nv = 26), and on the same
  XML without its ``<freejoint />`` (base fixed, nv = 20, as aplomb and Pinocchio).
- Pinocchio: (its CoM leaves out the root link, which a fixed base merges into the universe;
  the check adds it back) ``forwardKinematics`` + ``computeJointJacobians`` + 3 × ``getFrameJacobian``
  (``LOCAL_WORLD_ALIGNED``) + ``jacobianCenterOfMass(q)`` on ``urdf/robotis_op3.urdf``
  (fixed base, nv = 20); and the lean order, ``computeJointJacobians`` (which runs the
  forward kinematics itself) + 3 × ``getFrameJacobian`` + ``jacobianCenterOfMass`` without
  ``q`` (which reuses that forward pass).

Every solver gets the same joint angles by name (``0.1 · sin(j)`` for aplomb's joint ``j``),
and before timing the script checks that the CoM relative to the root body and the
Frobenius norms of all four Jacobians agree with aplomb's to 1e-9 (norms do not depend on
the column order). Times: median over REPS blocks of INNER sets, µs per set; MuJoCo and
Pinocchio called from Python, as they are used.

    hil-sim/peers/.venv/bin/python hil-sim/peers/kinematics_bench.py [--reps N] [--inner N]
        [--aplomb BINARY] [--json FILE]

Without ``--aplomb`` the binary is built first:
``cargo build --release --manifest-path hil-sim/peers/aplomb_kinematics/Cargo.toml`` (target
dir ``$CARGO_TARGET_DIR``, else the repository's ``target/``).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
MODELS = REPO.parent / "shared" / "models" / "robotis_op3"
MJCF = MODELS / "op3_nomesh.xml"
URDF = MODELS / "urdf" / "robotis_op3.urdf"
BODIES = ["l_el_link", "r_el_link", "l_ank_roll_link"]
ROOT = "body_link"
AGREEMENT = 1e-9


def median_us(step, reps: int, inner: int) -> tuple[float, float]:
    """Median and minimum µs per call of ``step`` over ``reps`` blocks of ``inner`` calls."""
    for _ in range(min(reps, 200) * inner // 10 + 1):
        step()
    per_call = []
    for _ in range(reps):
        start = time.perf_counter_ns()
        for _ in range(inner):
            step()
        per_call.append((time.perf_counter_ns() - start) / inner / 1e3)
    return statistics.median(per_call), min(per_call)


def processor() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def build_aplomb() -> Path:
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    manifest = HERE / "aplomb_kinematics" / "Cargo.toml"
    subprocess.run(
        ["cargo", "build", "--quiet", "--release", "--manifest-path", str(manifest)],
        check=True,
        env={**os.environ, "CARGO_TARGET_DIR": str(target)},
    )
    return target / "release" / "aplomb-kinematics-peer"


def run_aplomb(binary: Path, reps: int, inner: int) -> dict:
    out = subprocess.run(
        [str(binary), str(MJCF), ",".join(BODIES), str(reps), str(inner)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


class MujocoSet:
    """MuJoCo's set on one model; ``q`` by aplomb joint name."""

    def __init__(self, model: mujoco.MjModel, names: list[str], q: np.ndarray):
        self.m, self.d = model, mujoco.MjData(model)
        for name, angle in zip(names, q):
            self.d.qpos[model.joint(name).qposadr[0]] = angle
        self.ids = [model.body(b).id for b in BODIES]
        self.root = model.body(ROOT).id
        nv = model.nv
        self.jacp = [np.zeros((3, nv)) for _ in BODIES]
        self.jacr = [np.zeros((3, nv)) for _ in BODIES]
        self.jac_com = np.zeros((3, nv))
        # the hinge dofs (a free base adds 6 columns that aplomb's fixed root does not have)
        self.hinges = [model.jnt_dofadr[j] for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]

    def __call__(self) -> None:
        m, d = self.m, self.d
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        for body, jp, jr in zip(self.ids, self.jacp, self.jacr):
            mujoco.mj_jacBody(m, d, jp, jr, body)
        mujoco.mj_jacSubtreeCom(m, d, self.jac_com, self.root)

    def figures(self) -> dict:
        self()
        h = self.hinges
        return {
            "com_from_root": self.d.subtree_com[self.root] - self.d.xpos[self.root],
            "jac_norms": [np.linalg.norm(np.vstack([jp[:, h], jr[:, h]])) for jp, jr in zip(self.jacp, self.jacr)],
            "com_jac_norm": np.linalg.norm(self.jac_com[:, h]),
        }


class PinocchioSet:
    """Pinocchio's set; ``lean`` skips the separate forward kinematics and reuses it for the CoM."""

    def __init__(self, names: list[str], q_aplomb: np.ndarray, lean: bool):
        self.model = pin.buildModelFromUrdf(str(URDF))
        self.data = self.model.createData()
        self.q = pin.neutral(self.model)
        for name, angle in zip(names, q_aplomb):
            self.q[self.model.joints[self.model.getJointId(name)].idx_q] = angle
        self.frames = [self.model.getFrameId(b) for b in BODIES]
        self.root = self.model.getFrameId(ROOT)
        self.lean = lean
        self.jac = []

    def __call__(self) -> None:
        model, data, q = self.model, self.data, self.q
        if not self.lean:
            pin.forwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        self.jac = [pin.getFrameJacobian(model, data, f, pin.LOCAL_WORLD_ALIGNED) for f in self.frames]
        if self.lean:
            self.jac_com = pin.jacobianCenterOfMass(model, data, True)
        else:
            self.jac_com = pin.jacobianCenterOfMass(model, data, self.q, True)

    def figures(self) -> dict:
        self()
        pin.updateFramePlacements(self.model, self.data)
        root = self.data.oMf[self.root].translation
        # Pinocchio merges the fixed root link into the universe and leaves it out of the CoM;
        # aplomb's and MuJoCo's CoM include it: add it back for the comparison
        fixed = self.model.inertias[0]
        moving = pin.computeTotalMass(self.model)
        total = moving + fixed.mass
        com = (moving * self.data.com[0] + fixed.mass * fixed.lever) / total
        return {
            "com_from_root": com - root,
            "jac_norms": [np.linalg.norm(j) for j in self.jac],
            "com_jac_norm": np.linalg.norm(self.jac_com) * moving / total,
        }


def check(label: str, figures: dict, aplomb: dict) -> float:
    """Largest disagreement with aplomb's figures; fails above ``AGREEMENT``."""
    errors = [np.max(np.abs(np.asarray(figures["com_from_root"]) - np.asarray(aplomb["com_from_root"])))]
    errors += [abs(a - b) for a, b in zip(figures["jac_norms"], aplomb["jac_norms"])]
    errors.append(abs(figures["com_jac_norm"] - aplomb["com_jac_norm"]))
    worst = float(max(errors))
    if worst > AGREEMENT:
        sys.exit(f"kinematics_bench: {label} disagrees with aplomb by {worst:.3e} (> {AGREEMENT:g}): {figures} vs {aplomb}")
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=2000, help="timed blocks per solver (default 2000)")
    parser.add_argument("--inner", type=int, default=50, help="sets per block (default 50)")
    parser.add_argument("--aplomb", type=Path, help="aplomb-kinematics-peer binary (default: build it)")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()
    if not MJCF.exists() or not URDF.exists():
        sys.exit(f"kinematics_bench: {MODELS} not found (../shared next to the repository)")

    binary = args.aplomb or build_aplomb()
    # a short run for the joint names and the figures to check against
    reference = run_aplomb(binary, 10, 10)
    names, nq = reference["joints"], reference["nq"]
    q = np.array([0.1 * np.sin(j) for j in range(nq)])

    xml = MJCF.read_text()
    free = mujoco.MjModel.from_xml_path(str(MJCF))
    fixed = mujoco.MjModel.from_xml_string(xml.replace("<freejoint />", "").replace("<freejoint/>", ""))
    peers = [
        (f"MuJoCo {mujoco.__version__}, free base (nv {free.nv})", MujocoSet(free, names, q)),
        (f"MuJoCo {mujoco.__version__}, base fixed (nv {fixed.nv})", MujocoSet(fixed, names, q)),
        (f"Pinocchio {pin.__version__}, forwardKinematics + computeJointJacobians + …(q)", PinocchioSet(names, q, lean=False)),
        (f"Pinocchio {pin.__version__}, computeJointJacobians + … (one forward pass)", PinocchioSet(names, q, lean=True)),
    ]
    agreement = {label: check(label, s.figures(), reference) for label, s in peers}

    load_before = os.getloadavg()[0]
    rows = []
    aplomb = run_aplomb(binary, args.reps, args.inner)
    rows.append((f"aplomb (Rust, nq {aplomb['nq']})", aplomb["median_us"], aplomb["min_us"], float("nan")))
    for label, step in peers:
        med, low = median_us(step, args.reps, args.inner)
        rows.append((label, med, low, agreement[label]))
    # what the timing loop itself costs a Python peer: calling a function that does nothing
    med, low = median_us(lambda: None, args.reps, args.inner)
    rows.append(("(Python timing loop calling an empty function)", med, low, float("nan")))
    load_after = os.getloadavg()[0]

    base = rows[0][1]
    now = datetime.datetime.now(datetime.timezone.utc)
    print(f"OP3 kinematics set (FK + CoM + 3 body Jacobians + CoM Jacobian), {now:%Y-%m-%d %H:%M} UTC,")
    print(f"{processor()}, {os.cpu_count()} cores, load average {load_before:.1f} → {load_after:.1f};")
    print(f"median (min) over {args.reps} blocks of {args.inner} sets.\n")
    print("| solver | µs per set (median) | min | ratio to aplomb | largest disagreement with aplomb |")
    print("|---|---|---|---|---|")
    for label, med, low, worst in rows:
        agree = "–" if worst != worst else f"{worst:.1e}"
        print(f"| {label} | {med:.3f} | {low:.3f} | {med / base:.1f} | {agree} |")
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "utc": now.isoformat(),
                    "load": [load_before, load_after],
                    "rows": [{"solver": r[0], "median_us": r[1], "min_us": r[2], "ratio": r[1] / base} for r in rows],
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
