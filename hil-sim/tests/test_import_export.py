"""aplomb's import of the shared robots against MuJoCo's compiler, through `aplomb export`.

For each shared model (../shared/models; skipped with the reason printed when absent), MuJoCo
compiles the original file and `aplomb export` writes aplomb's model of it, every body's
inertial at full precision; the two must agree on every body's mass, centre of mass and
inertia tensor (rotated into the body frame) to 1e-9 relative (SO-ARM100 and
OpenManipulator-X take bodies' masses from their mesh geoms). The export itself then
compiles in MuJoCo (fixed base, and floating with a floor for the humanoids) with the same
masses, body frames at q = 0, joints and actuator gains, force and control ranges.

Reproduce (prints the largest disagreement per model with `-s`):
    hil-sim/.venv/bin/python -m pytest -c hil-sim/pytest.ini --rootdir hil-sim hil-sim/tests/test_import_export.py -s
"""

from __future__ import annotations

import pathlib
import subprocess
import sys
from xml.etree import ElementTree

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "oracle"))
import kinematics as oracle  # noqa: E402

TOLERANCE = 1e-9

MODELS = {
    "op3": ("robotis_op3/op3_nomesh.xml", True),
    "op3_urdf": ("robotis_op3/urdf/robotis_op3.urdf", False),
    "so_arm100": ("trs_so_arm100/so_arm100_nomesh.xml", False),
    "so_arm100_mesh": ("trs_so_arm100_mesh/so_arm100.xml", False),
    "open_manipulator_x": ("robotis_open_manipulator_x/open_manipulator_x.xml", False),
    "berkeley_humanoid": ("berkeley_humanoid/berkeley_humanoid_nomesh.xml", True),
}


def export(aplomb_bin, robot, out, *flags):
    result = subprocess.run([str(aplomb_bin), "export", str(robot), "-o", str(out), *flags], capture_output=True, text=True)
    assert result.returncode == 0, f"aplomb export {robot}: {result.stderr}"


def exported_inertials(path) -> dict:
    """Body name -> (mass, centre, 3 x 3 inertia) as written by `aplomb export`."""
    out = {}
    for body in ElementTree.parse(path).getroot().iter("body"):
        i = body.find("inertial")
        if i is None:
            continue
        f = [float(x) for x in i.get("fullinertia").split()]
        tensor = np.array([[f[0], f[3], f[4]], [f[3], f[1], f[5]], [f[4], f[5], f[2]]])
        out[body.get("name")] = (float(i.get("mass")), np.array([float(x) for x in i.get("pos").split()]), tensor)
    return out


def body_tensor(model, b) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, model.body_iquat[b])
    r = r.reshape(3, 3)
    return r @ np.diag(model.body_inertia[b]) @ r.T


def load(robot):
    """MuJoCo's model of an MJCF file, or of a URDF with every link kept (the oracle's loader)."""
    return oracle.load_model(robot)


@pytest.mark.parametrize("label", sorted(MODELS))
def test_masses_centres_and_inertias_agree_with_mujoco(label, shared_models, aplomb_bin, tmp_path):
    robot = shared_models / MODELS[label][0]
    out = tmp_path / "export.xml"
    export(aplomb_bin, robot, out)
    ours = exported_inertials(out)
    model = load(robot)
    worst = {"mass": 0.0, "com": 0.0, "inertia": 0.0}
    compared = 0
    for b in range(1, model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        mass, com, tensor = ours.get(name, (0.0, np.zeros(3), np.zeros((3, 3))))
        theirs = body_tensor(model, b)
        if model.body_mass[b] == 0.0 and mass == 0.0:
            continue
        compared += 1
        worst["mass"] = max(worst["mass"], abs(mass - model.body_mass[b]) / model.body_mass[b])
        worst["com"] = max(worst["com"], np.linalg.norm(com - model.body_ipos[b]) / max(np.linalg.norm(model.body_ipos[b]), 1e-12))
        worst["inertia"] = max(worst["inertia"], np.abs(tensor - theirs).max() / np.abs(theirs).max())
    print(f"\n{label}: {compared} bodies, largest relative difference " + " ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert compared >= 4
    assert all(v <= TOLERANCE for v in worst.values()), f"{label}: {worst}"


def named(model, kind, n):
    return {mujoco.mj_id2name(model, kind, k): k for k in range(n)}


@pytest.mark.parametrize("label", sorted(MODELS))
def test_the_export_compiles_with_the_same_bodies_joints_and_actuators(label, shared_models, aplomb_bin, tmp_path):
    file, floating = MODELS[label]
    robot = shared_models / file
    out = tmp_path / "export.xml"
    export(aplomb_bin, robot, out, *(["--floating-base", "--scene"] if floating else []))
    ours, theirs = mujoco.MjModel.from_xml_path(str(out)), load(robot)
    ours_data, theirs_data = mujoco.MjData(ours), mujoco.MjData(theirs)
    mujoco.mj_kinematics(ours, ours_data)
    mujoco.mj_kinematics(theirs, theirs_data)
    a, b = named(ours, mujoco.mjtObj.mjOBJ_BODY, ours.nbody), named(theirs, mujoco.mjtObj.mjOBJ_BODY, theirs.nbody)
    common = [n for n in b if n in a and n != "world"]
    assert len(common) >= len(b) - 2, f"bodies missing from the export: {set(b) - set(a)}"
    # boundmass lifts the exported massless bodies to 1e-9 kg
    assert abs(ours.body_mass.sum() - theirs.body_mass.sum()) < 1e-6
    for name in common:
        i, j = a[name], b[name]
        assert ours.body_mass[i] == pytest.approx(theirs.body_mass[j], rel=1e-9, abs=2e-9), name
        # frames relative to the root (the floating root's placement may differ)
        assert np.allclose(ours_data.xpos[i] - ours_data.xpos[1], theirs_data.xpos[j] - theirs_data.xpos[1], atol=1e-9), name
    ja, jb = named(ours, mujoco.mjtObj.mjOBJ_JOINT, ours.njnt), named(theirs, mujoco.mjtObj.mjOBJ_JOINT, theirs.njnt)
    moving = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    hinges = [n for n in jb if int(theirs.jnt_type[jb[n]]) in moving]
    assert set(hinges) <= set(ja)
    for name in hinges:
        i, j = ja[name], jb[name]
        assert np.allclose(ours.jnt_axis[i], theirs.jnt_axis[j], atol=1e-12), name
        assert bool(ours.jnt_limited[i]) == bool(theirs.jnt_limited[j]), name
        if theirs.jnt_limited[j]:
            assert np.allclose(ours.jnt_range[i], theirs.jnt_range[j]), name
    for k in range(theirs.nu):
        if theirs.actuator_trntype[k] != mujoco.mjtTrn.mjTRN_JOINT:
            continue
        joint = mujoco.mj_id2name(theirs, mujoco.mjtObj.mjOBJ_JOINT, theirs.actuator_trnid[k, 0])
        i = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_ACTUATOR, joint)
        assert i >= 0, f"no actuator for {joint}"
        assert ours.actuator_gainprm[i, 0] == pytest.approx(theirs.actuator_gainprm[k, 0]), joint
        # kv: in the export it is joint damping (the servo's back-EMF); MuJoCo's from dampratio
        kv = -theirs.actuator_biasprm[k, 2]
        dof = ours.jnt_dofadr[ja[joint]]
        damping = ours.dof_damping[dof] - theirs.dof_damping[theirs.jnt_dofadr[jb[joint]]]
        assert damping == pytest.approx(kv, rel=1e-9, abs=1e-12), f"{joint}: kv {kv} vs exported damping {damping}"
        if theirs.actuator_forcelimited[k]:
            assert np.allclose(ours.actuator_forcerange[i], theirs.actuator_forcerange[k]), joint
        if theirs.actuator_ctrllimited[k]:
            assert np.allclose(ours.actuator_ctrlrange[i], theirs.actuator_ctrlrange[k], atol=1e-12), joint
    print(f"\n{label}: export compiles; {len(common)} bodies, {len(hinges)} joints, {theirs.nu} actuators agree")
