#!/usr/bin/env python3
"""MuJoCo's forward kinematics, Jacobians and centre of mass, in the JSON of `aplomb kinematics`.

The independent reference for `aplomb kinematics`: the same model file (MJCF, or URDF through
MuJoCo's own URDF loader) and the same joint configurations give the same JSON schema, computed
by MuJoCo (mj_kinematics + mj_comPos, mj_jac at each body origin, mj_jacSubtreeCom).

    kinematics.py ROBOT.xml|ROBOT.urdf --configs CONFIGS.json

CONFIGS.json is a JSON array of objects mapping joint name -> angle in rad (m for slides);
missing joints stay at their qpos0 (0 for hinges and slides). Output (stdout):

    {"joints": [...], "mass": m, "configurations": [{"com": [x, y, z],
      "com_jacobian": 3 x n, "bodies": {NAME: {"position", "rotation" (3 x 3 rows),
      "jacobian_linear" (3 x n), "jacobian_angular" (3 x n)}}}]}

Conventions, matching aplomb's: world frame; body frames are MuJoCo body frames (`xpos`,
`xmat`), which are the URDF link frames for a URDF; Jacobians at the body origin. A free
(or ball) joint is held at qpos0 and its dofs are left out, so the columns are the hinge and
slide joints only, in MuJoCo's joint order, named in `joints`. Unnamed bodies and the world
body are left out of `bodies`. The mass is the sum of every body's mass.

URDF: MuJoCo fuses fixed links into their parent by default; this script adds
`<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>` so that every URDF
link stays a body.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys

import mujoco
import numpy as np

URDF_COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>'


def load_model(path: str | pathlib.Path) -> mujoco.MjModel:
    """The MuJoCo model of an MJCF file, or of a URDF file with every link kept as a body."""
    path = pathlib.Path(path)
    if path.suffix.lower() != ".urdf":
        return mujoco.MjModel.from_xml_path(str(path))
    text = path.read_text()
    if "<mujoco" not in text:
        match = re.search(r"<robot\b[^>]*>", text)
        if match is None:
            raise ValueError(f"{path}: no <robot> element")
        text = text[: match.end()] + URDF_COMPILER + text[match.end() :]
    return mujoco.MjModel.from_xml_string(text)


def joint_columns(model: mujoco.MjModel) -> tuple[list[str], list[int], list[int]]:
    """Names, qpos addresses and dof addresses of the hinge and slide joints, in model order."""
    names, qpos, dofs = [], [], []
    for j in range(model.njnt):
        if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}")
            qpos.append(int(model.jnt_qposadr[j]))
            dofs.append(int(model.jnt_dofadr[j]))
    return names, qpos, dofs


def joint_ranges(model: mujoco.MjModel, unlimited: float = 1.5) -> dict[str, tuple[float, float]]:
    """Range of each hinge/slide joint by name; ±`unlimited` for unlimited joints."""
    names, _, _ = joint_columns(model)
    ranges = {}
    for name in names:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if model.jnt_limited[j]:
            ranges[name] = (float(model.jnt_range[j, 0]), float(model.jnt_range[j, 1]))
        else:
            ranges[name] = (-unlimited, unlimited)
    return ranges


def kinematics(model: mujoco.MjModel, configurations: list[dict[str, float]]) -> dict:
    """The `aplomb kinematics` JSON of `model` at each configuration, computed by MuJoCo."""
    names, qpos_adr, dof_adr = joint_columns(model)
    index = {name: i for i, name in enumerate(names)}
    data = mujoco.MjData(model)
    bodies = [
        (b, mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b))
        for b in range(1, model.nbody)
    ]
    bodies = [(b, name) for b, name in bodies if name]
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    out = []
    for k, configuration in enumerate(configurations):
        data.qpos[:] = model.qpos0
        for name, angle in configuration.items():
            if name not in index:
                raise KeyError(f"configuration {k}: unknown joint `{name}`")
            data.qpos[qpos_adr[index[name]]] = float(angle)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        entry = {"bodies": {}}
        for b, name in bodies:
            mujoco.mj_jac(model, data, jacp, jacr, data.xpos[b], b)
            entry["bodies"][name] = {
                "position": data.xpos[b].tolist(),
                "rotation": data.xmat[b].reshape(3, 3).tolist(),
                "jacobian_linear": jacp[:, dof_adr].tolist(),
                "jacobian_angular": jacr[:, dof_adr].tolist(),
            }
        # whole-body CoM: the world body's subtree
        mujoco.mj_jacSubtreeCom(model, data, jacp, 0)
        entry["com"] = data.subtree_com[0].tolist()
        entry["com_jacobian"] = jacp[:, dof_adr].tolist()
        out.append(entry)
    return {"joints": names, "mass": float(np.sum(model.body_mass)), "configurations": out}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("robot", help="an MJCF (.xml) or URDF (.urdf) file")
    parser.add_argument("--configs", required=True, help="JSON array of {joint name: angle}")
    args = parser.parse_args(argv)
    configurations = json.loads(pathlib.Path(args.configs).read_text())
    if not isinstance(configurations, list) or not all(isinstance(c, dict) for c in configurations):
        print(f"{args.configs}: expected a JSON array of objects", file=sys.stderr)
        return 2
    try:
        result = kinematics(load_model(args.robot), configurations)
    except (KeyError, ValueError) as error:
        print(f"{args.configs}: {error}", file=sys.stderr)
        return 2
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
