"""`aplomb kinematics` against MuJoCo (hil-sim/oracle/kinematics.py) on random configurations.

For each robot, 100 random joint configurations (uniform within the joint limits, ±1.5 rad for
unlimited joints; fixed seed) go through both; body poses, body Jacobians, the centre of mass,
its Jacobian and the total mass must agree to 1e-9 (m, rad, m/rad, kg). Robots: the shared
OP3 (MJCF and URDF), SO-ARM100 and Berkeley Humanoid, and every robot of configs/, which
aplomb exports to MJCF for MuJoCo. The largest disagreement of each model is printed (see it
with `pytest -s`).

Reproduce:
    CARGO_TARGET_DIR=... hil-sim/.venv/bin/python -m pytest hil-sim/tests/test_kinematics.py -s
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
from xml.etree import ElementTree

import numpy as np
import pytest

HIL_SIM = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HIL_SIM / "oracle"))
import kinematics as oracle  # noqa: E402

CONFIGS = HIL_SIM.parent / "configs"
N_CONFIGURATIONS = 100
SEED = 20260
TOLERANCE = 1e-9

SHARED = {
    "op3_mjcf": "robotis_op3/op3_nomesh.xml",
    "op3_urdf": "robotis_op3/urdf/robotis_op3.urdf",
    "so_arm100": "trs_so_arm100/so_arm100_nomesh.xml",
    "berkeley_humanoid": "berkeley_humanoid/berkeley_humanoid_nomesh.xml",
}


def random_configurations(model, n: int, seed: int) -> list[dict[str, float]]:
    """`n` configurations, each joint uniform within its MuJoCo range (±1.5 rad if unlimited)."""
    ranges = oracle.joint_ranges(model, unlimited=1.5)
    rng = np.random.default_rng(seed)
    return [{name: float(rng.uniform(lo, hi)) for name, (lo, hi) in ranges.items()} for _ in range(n)]


def run_aplomb(aplomb_bin: pathlib.Path, robot: pathlib.Path, configurations, tmp_path) -> dict:
    path = tmp_path / "configurations.json"
    path.write_text(json.dumps(configurations))
    result = subprocess.run(
        [str(aplomb_bin), "kinematics", str(robot), "--configs", str(path)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, f"aplomb kinematics {robot} failed: {result.stderr}"
    return json.loads(result.stdout)


def largest_disagreement(ours: dict, mujoco: dict) -> tuple[dict[str, float], list[str]]:
    """The largest absolute difference of each quantity, and the bodies compared."""
    assert sorted(ours["joints"]) == sorted(mujoco["joints"]), "the same moving joints"
    # MuJoCo's columns reordered into aplomb's
    order = [mujoco["joints"].index(name) for name in ours["joints"]]
    bodies = [name for name in mujoco["configurations"][0]["bodies"] if name in ours["configurations"][0]["bodies"]]
    missing = set(mujoco["configurations"][0]["bodies"]) - set(bodies)
    assert not missing, f"MuJoCo bodies that aplomb does not report: {sorted(missing)}"
    worst = {k: 0.0 for k in ("mass", "position", "rotation", "jacobian_linear", "jacobian_angular", "com", "com_jacobian")}
    worst["mass"] = abs(ours["mass"] - mujoco["mass"])
    assert len(ours["configurations"]) == len(mujoco["configurations"])
    for a, m in zip(ours["configurations"], mujoco["configurations"]):
        worst["com"] = max(worst["com"], np.abs(np.subtract(a["com"], m["com"])).max())
        jc = np.array(m["com_jacobian"])[:, order]
        worst["com_jacobian"] = max(worst["com_jacobian"], np.abs(np.array(a["com_jacobian"]) - jc).max(initial=0.0))
        for name in bodies:
            ab, mb = a["bodies"][name], m["bodies"][name]
            worst["position"] = max(worst["position"], np.abs(np.subtract(ab["position"], mb["position"])).max())
            worst["rotation"] = max(worst["rotation"], np.abs(np.subtract(ab["rotation"], mb["rotation"])).max())
            for key in ("jacobian_linear", "jacobian_angular"):
                diff = np.abs(np.array(ab[key]) - np.array(mb[key])[:, order]).max(initial=0.0)
                worst[key] = max(worst[key], diff)
    return worst, bodies


def check(label: str, ours: dict, mujoco: dict) -> None:
    worst, bodies = largest_disagreement(ours, mujoco)
    figures = " ".join(f"{k}={v:.2e}" for k, v in worst.items())
    print(
        f"\nkinematics agreement {label}: {len(ours['joints'])} joints, {len(bodies)} bodies, "
        f"{len(ours['configurations'])} configurations, largest {max(worst.values()):.2e} ({figures})"
    )
    assert len(bodies) >= 2, f"{label}: too few bodies in common: {bodies}"
    bad = {k: v for k, v in worst.items() if not v <= TOLERANCE}
    assert not bad, f"{label}: aplomb and MuJoCo disagree beyond {TOLERANCE}: {bad}"


@pytest.mark.parametrize("label", sorted(SHARED))
def test_shared_model_agrees_with_mujoco(label, shared_models, aplomb_bin, tmp_path):
    robot = shared_models / SHARED[label]
    model = oracle.load_model(robot)
    configurations = random_configurations(model, N_CONFIGURATIONS, SEED)
    ours = run_aplomb(aplomb_bin, robot, configurations, tmp_path)
    check(label, ours, oracle.kinematics(model, configurations))


@pytest.mark.parametrize("robot", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.stem)
def test_config_exported_to_mjcf_agrees_with_mujoco(robot, aplomb_bin, tmp_path):
    exported = tmp_path / f"{robot.stem}.xml"
    result = subprocess.run(
        [str(aplomb_bin), "kinematics", str(robot), "--export-mjcf", str(exported)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, f"export of {robot} failed: {result.stderr}"
    model = oracle.load_model(exported)
    configurations = random_configurations(model, N_CONFIGURATIONS, SEED)
    ours = run_aplomb(aplomb_bin, robot, configurations, tmp_path)
    theirs = oracle.kinematics(model, configurations)
    # MuJoCo refuses massless moving bodies, so the export sets <compiler boundmass>: every body
    # that is massless in aplomb weighs exactly that much in MuJoCo. That mass is the export's,
    # not a kinematic disagreement: take it off MuJoCo's total (its effect on the CoM, about
    # n · boundmass · 1 m / M, stays inside the tolerance and is still compared).
    bound = boundmass(exported)
    raised = int(np.sum(model.body_mass == bound)) if bound > 0 else 0
    theirs["mass"] -= raised * bound
    note = f" ({raised} massless bodies at MuJoCo's boundmass {bound:g} kg taken off its mass)" if raised else ""
    check(f"configs/{robot.name}{note}", ours, theirs)


def boundmass(mjcf: pathlib.Path) -> float:
    """The `<compiler boundmass>` of an MJCF file, 0 when absent."""
    compiler = ElementTree.parse(mjcf).getroot().find("compiler")
    return float(compiler.get("boundmass", "0")) if compiler is not None else 0.0


# Every MJCF feature the importer has to get right for kinematics: orientation forms, a body
# with several joints (split by the importer), joint anchors, a slide joint, a free root
# held at qpos0, geom-derived inertia, frames.
FEATURES_MJCF = """<mujoco model="features">
  <compiler angle="degree" eulerseq="zyx"/>
  <worldbody>
    <body name="torso" pos="0.1 -0.2 0.8" euler="10 -20 30">
      <freejoint/>
      <geom type="box" size="0.1 0.08 0.15" density="900"/>
      <body name="shoulder" pos="0 0.12 0.1" axisangle="1 1 0 35">
        <joint name="sh_x" axis="1 0 0" range="-90 90"/>
        <joint name="sh_y" axis="0 1 0" pos="0 0.01 0.02"/>
        <joint name="sh_z" axis="0.2 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.03"/>
        <frame pos="0 0 -0.25" zaxis="0 1 1">
          <body name="forearm">
            <joint name="elbow" axis="0 1 0" pos="0.01 0 0" range="0 150"/>
            <inertial pos="0.02 0 -0.1" mass="0.7" diaginertia="0.004 0.004 0.001"/>
            <body name="slider" xyaxes="0 1 0 -1 0 1">
              <joint name="extend" type="slide" axis="0 0 -1" range="0 0.1"/>
              <geom type="sphere" size="0.03" pos="0 0 -0.05" mass="0.2"/>
            </body>
          </body>
        </frame>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_mjcf_features_agree_with_mujoco(aplomb_bin, tmp_path):
    robot = tmp_path / "features.xml"
    robot.write_text(FEATURES_MJCF)
    model = oracle.load_model(robot)
    configurations = random_configurations(model, N_CONFIGURATIONS, SEED)
    ours = run_aplomb(aplomb_bin, robot, configurations, tmp_path)
    assert not any("/" in b for b in ours["configurations"][0]["bodies"]), "helper bodies are left out"
    check("inline MJCF features", ours, oracle.kinematics(model, configurations))


def test_configs_are_present():
    names = {p.stem for p in CONFIGS.glob("*.yaml")}
    assert {"op3", "so_arm100", "fern", "bird", "human"} <= names, f"configs/ holds {sorted(names)}"


def test_oracle_agrees_with_its_own_finite_differences(shared_models):
    """The oracle's Jacobians are MuJoCo's; check that they are what we think (central
    differences of MuJoCo's own positions), so a disagreement above is aplomb's."""
    model = oracle.load_model(shared_models / SHARED["op3_mjcf"])
    names = oracle.joint_columns(model)[0]
    base = random_configurations(model, 1, SEED + 1)[0]
    h = 1e-6
    nominal = oracle.kinematics(model, [base])["configurations"][0]
    worst = 0.0
    for i, name in enumerate(names):
        plus, minus = dict(base), dict(base)
        plus[name] += h
        minus[name] -= h
        p, m = oracle.kinematics(model, [plus, minus])["configurations"]
        fd = (np.array(p["com"]) - np.array(m["com"])) / (2 * h)
        worst = max(worst, np.abs(fd - np.array(nominal["com_jacobian"])[:, i]).max())
        for body in nominal["bodies"]:
            fd = (np.array(p["bodies"][body]["position"]) - np.array(m["bodies"][body]["position"])) / (2 * h)
            worst = max(worst, np.abs(fd - np.array(nominal["bodies"][body]["jacobian_linear"])[:, i]).max())
    assert worst < 1e-7, f"MuJoCo Jacobians vs finite differences: {worst}"


def test_comparison_detects_a_10_nm_shift(aplomb_bin, tmp_path):
    """The comparison is sharp: moving one joint of the exported OP3 by 1e-8 m fails it."""
    robot = CONFIGS / "op3.yaml"
    exported = tmp_path / "op3.xml"
    subprocess.run([str(aplomb_bin), "kinematics", str(robot), "--export-mjcf", str(exported)], check=True)
    text = exported.read_text()
    anchor = '<body name="l_knee_link" pos="0 0 -0.11015"'
    assert anchor in text, "the exported OP3 places l_knee_link at (0, 0, -0.11015)"
    exported.write_text(text.replace(anchor, '<body name="l_knee_link" pos="0 0 -0.11015001"'))
    model = oracle.load_model(exported)
    configurations = random_configurations(model, 3, SEED)
    ours = run_aplomb(aplomb_bin, robot, configurations, tmp_path)
    worst, _ = largest_disagreement(ours, oracle.kinematics(model, configurations))
    assert 0.5e-8 < worst["position"] < 2e-8, f"a 1e-8 m shift shows as {worst['position']}"
    with pytest.raises(AssertionError, match="disagree beyond"):
        check("shifted op3", ours, oracle.kinematics(model, configurations))
