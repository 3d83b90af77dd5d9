"""The MJCF that hil-sim's plant steps is the one aplomb exports of configs/op3.yaml
(`aplomb export --floating-base --scene`); ../shared/models/robotis_op3 (MuJoCo Menagerie's OP3,
nobody here wrote it) is the external cross-check: same masses, frames and actuator parameters.

Differences by construction, not checked: the root's placement (0.3 m there, the soles on the
floor here), the principal axes of the inertias (configs/op3.yaml aligns them with the links),
the collision geometry (Menagerie: two boxes per foot and body primitives; the export: one
box per sole, the minimum-area rectangle of its polygon, nothing else) and contact softness.
"""

from __future__ import annotations

import subprocess

import mujoco
import numpy as np
import pytest

from conftest import REPO


@pytest.fixture(scope="module")
def models(aplomb_bin, shared_models, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "op3.xml"
    subprocess.run(
        [str(aplomb_bin), "export", str(REPO / "configs" / "op3.yaml"), "-o", str(out), "--floating-base", "--scene"],
        check=True,
        capture_output=True,
    )
    exported = mujoco.MjModel.from_xml_path(str(out))
    shared = mujoco.MjModel.from_xml_path(str(shared_models / "robotis_op3" / "op3_nomesh.xml"))
    return exported, shared


def named(model, kind, n):
    return {mujoco.mj_id2name(model, kind, k): k for k in range(n)}


def test_same_bodies_masses_and_frames(models):
    ours, theirs = models
    a, b = named(ours, mujoco.mjtObj.mjOBJ_BODY, ours.nbody), named(theirs, mujoco.mjtObj.mjOBJ_BODY, theirs.nbody)
    assert set(a) == set(b), set(a) ^ set(b)
    assert ours.body_mass.sum() == pytest.approx(3.14747, abs=1e-9)
    assert ours.body_mass.sum() == pytest.approx(theirs.body_mass.sum(), abs=1e-9)
    for name, i in a.items():
        j = b[name]
        assert ours.body_mass[i] == pytest.approx(theirs.body_mass[j], abs=1e-9), name
        assert np.allclose(ours.body_ipos[i], theirs.body_ipos[j], atol=1e-9), name
        assert np.allclose(np.sort(ours.body_inertia[i]), np.sort(theirs.body_inertia[j]), rtol=0.035, atol=1e-12), name  # two-digit moments in the yaml: ≤ 3.03 %
        if name not in ("world", "body_link"):  # the root's placement differs by design
            assert np.allclose(ours.body_pos[i], theirs.body_pos[j], atol=1e-9), name
            assert np.allclose(ours.body_quat[i], theirs.body_quat[j], atol=1e-9), name


def test_same_joints_and_actuators(models):
    ours, theirs = models
    a, b = named(ours, mujoco.mjtObj.mjOBJ_JOINT, ours.njnt), named(theirs, mujoco.mjtObj.mjOBJ_JOINT, theirs.njnt)
    hinges = {n for n in a if ours.jnt_type[a[n]] == mujoco.mjtJoint.mjJNT_HINGE}
    assert len(hinges) == 20 and hinges <= set(b)
    for name in hinges:
        i, j = a[name], b[name]
        assert np.allclose(ours.jnt_axis[i], theirs.jnt_axis[j]), name
        di, dj = ours.jnt_dofadr[i], theirs.jnt_dofadr[j]
        assert ours.dof_armature[di] == pytest.approx(theirs.dof_armature[dj]), name
        assert ours.dof_frictionloss[di] == pytest.approx(theirs.dof_frictionloss[dj]), name
        ai = mujoco.mj_name2id(ours, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        aj = [k for k in range(theirs.nu) if theirs.actuator_trnid[k, 0] == j][0]
        assert ours.actuator_gainprm[ai, 0] == pytest.approx(theirs.actuator_gainprm[aj, 0]), name  # kp
        assert np.allclose(ours.actuator_biasprm[ai, :3], theirs.actuator_biasprm[aj, :3]), name  # -kp, -kv
        assert np.allclose(ours.actuator_forcerange[ai], theirs.actuator_forcerange[aj]), name


def test_same_joint_damping(models):
    ours, theirs = models
    for k in range(ours.njnt):
        if ours.jnt_type[k] != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        name = mujoco.mj_id2name(ours, mujoco.mjtObj.mjOBJ_JOINT, k)
        j = mujoco.mj_name2id(theirs, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert ours.dof_damping[ours.jnt_dofadr[k]] == pytest.approx(theirs.dof_damping[theirs.jnt_dofadr[j]]), name
