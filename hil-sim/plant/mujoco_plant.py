"""The MuJoCo plant behind the emulated Dynamixel bus.

One `MujocoPlant` holds the MJCF that `aplomb export --floating-base --scene` wrote for a robot
file, and answers the emulator's lock-step requests: each `StepRequest`'s goal positions
(motor-side rad, `pulse · 2π/4096`) become position-actuator controls (joint rad), MuJoCo steps
`dt` in `timestep` sub-steps, and the `StepReply` carries each servo's present position,
velocity and torque (motor side again) plus the foot–floor contacts per foot-sensor channel.

Calibration is the one aplomb's Dynamixel backend uses (crates/hal-dynamixel/src/bus.rs):
`joint = direction · (pulses − zero) · 2π/4096 / gear_ratio` with `zero = 2048 + zero_offset ·
4096/2π`, so `motor_rad = zero · 2π/4096 + direction · joint · gear_ratio`.

Torque off makes a servo limp (its actuator gives no force), as a real servo is. A torque
limit in a request (Goal Current in current-based position mode) bounds the actuator's force.

The trunk's motion as an IMU on it measures it (`imu()`), for the emulator's OpenCR: angular
velocity and specific force (acceleration minus gravity, +g up at rest) in the trunk's frame,
and its orientation quaternion (w, x, y, z) in the world.

The truth of each step (`truth()`): MuJoCo's CoM, the contact points and their top-view hull,
the signed margin of the CoM's ground projection (positive inside), the trunk's tilt and
height, the effector (site) positions and each joint's sag (command minus actual angle).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from . import geometry

RAD_PER_PULSE = 2.0 * math.pi / 4096.0
MAX_CONTACTS_PER_CHANNEL = 16


@dataclasses.dataclass
class ServoMap:
    """One emulated servo: its bus id and the joint it drives."""

    id: int
    joint: str
    zero_pulses: float = 2048.0
    direction: float = 1.0
    gear_ratio: float = 1.0

    def joint_of_motor(self, motor_rad: float) -> float:
        return self.direction * (motor_rad - self.zero_pulses * RAD_PER_PULSE) / self.gear_ratio

    def motor_of_joint(self, joint_rad: float) -> float:
        return self.zero_pulses * RAD_PER_PULSE + self.direction * joint_rad * self.gear_ratio


@dataclasses.dataclass
class FallDetector:
    """The robot has fallen when its trunk tilts more than `max_tilt` (rad) from upright or
    its trunk origin drops below `min_height` (m). Latches the first time and reason.

    `min_height` lies below every posture the OP3 can stand in: with its trunk within 30° and
    its CoM over a flat sole, a deep squat brings the trunk origin down to 0.060 m (swept over
    knee and hip pitch in the exported model; 0.279 m standing). Only the soles collide in
    the exported robot, so a fallen trunk sinks through the floor, past it."""

    max_tilt: float = math.radians(30.0)
    min_height: float = 0.05
    time: float | None = None
    reason: str | None = None

    def update(self, time: float, tilt: float, height: float) -> bool:
        if self.time is None:
            if tilt > self.max_tilt:
                self.time, self.reason = time, f"trunk tilt {math.degrees(tilt):.1f}° > {math.degrees(self.max_tilt):.0f}°"
            elif height < self.min_height:
                self.time, self.reason = time, f"trunk height {height:.3f} m < {self.min_height:.3f} m"
        return self.time is not None


class MujocoPlant:
    """MuJoCo model of the robot, stepped by the emulator's requests."""

    def __init__(
        self,
        xml_path,
        servos: list[ServoMap],
        soles: list[tuple[str, str]],
        trunk: str,
        timestep: float = 0.002,
        voltage: float = 12.0,
    ):
        """`servos` in the emulator's order; `soles` = [(sole name, body name)] per sensor
        channel; `trunk` = the body whose tilt and height the fall detector watches."""
        self.model = mujoco.MjModel.from_xml_path(str(xml_path))
        self.model.opt.timestep = timestep
        self.data = mujoco.MjData(self.model)
        self.servos = servos
        self.voltage = voltage
        m = self.model
        self.actuator = []
        self.qadr = []
        self.dadr = []
        for s in servos:
            a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, s.joint)
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, s.joint)
            if a < 0 or j < 0:
                raise ValueError(f"{xml_path}: servo {s.id} drives joint `{s.joint}`, which has no actuator or joint")
            self.actuator.append(a)
            self.qadr.append(m.jnt_qposadr[j])
            self.dadr.append(m.jnt_dofadr[j])
        self.actuator = np.array(self.actuator)
        self.qadr = np.array(self.qadr)
        self.dadr = np.array(self.dadr)
        self.gain = m.actuator_gainprm[self.actuator, 0].copy()
        self.bias = m.actuator_biasprm[self.actuator, :3].copy()
        self.force_limited = m.actuator_forcelimited[self.actuator].copy()
        self.force_range = m.actuator_forcerange[self.actuator].copy()
        self.torque_on = np.ones(len(servos), dtype=bool)
        self.floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if self.floor < 0:
            raise ValueError(f"{xml_path}: no geom `floor` (export with --scene)")
        self.sole_names = [name for name, _ in soles]
        self.sole_body = []
        for name, body in soles:
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
            if b < 0:
                raise ValueError(f"{xml_path}: sole `{name}` is on body `{body}`, which the model does not have")
            self.sole_body.append(b)
        self.trunk = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, trunk)
        if self.trunk < 0:
            raise ValueError(f"{xml_path}: no trunk body `{trunk}`")
        self.sites = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, k): k for k in range(m.nsite)}
        self.root_body = 1  # the first body under the world: the floating base
        self.steps = 0
        self._force = np.zeros(6)
        mujoco.mj_forward(m, self.data)
        # the controller's world frame: each sole body's pose with every joint at its qpos0
        self.sole_pose0 = [(self.data.xpos[b].copy(), self.data.xmat[b].reshape(3, 3).copy()) for b in self.sole_body]

    # -- set-up ---------------------------------------------------------------------------

    def settle(self, seconds: float = 1.0, rest: np.ndarray | None = None, rounds: int = 12) -> float:
        """Brings the robot to rest on its feet with every joint at `rest` (default 0) before
        the controller takes over: the servo goals are raised by each joint's sag, found by
        fixed-point iteration (goal += rest − actual, `rounds` times), then held for `seconds`
        of simulated time. Returns the largest |actual − rest| left, rad.

        Why: the controller's world frame is its robot file's frame at its rest posture (soles
        on z = 0); starting MuJoCo exactly there makes the two frames coincide."""
        rest = np.zeros(len(self.servos)) if rest is None else np.asarray(rest, dtype=float)
        goal = rest.copy()
        n = int(round(seconds / self.model.opt.timestep))
        for _ in range(rounds):
            self.data.ctrl[self.actuator] = goal
            for _ in range(n):
                mujoco.mj_step(self.model, self.data)
            goal = goal + (rest - self.data.qpos[self.qadr])
        self.data.ctrl[self.actuator] = goal
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        return float(np.max(np.abs(self.data.qpos[self.qadr] - rest)))

    # -- lock-step ------------------------------------------------------------------------

    def _set_torque(self, k: int, on: bool) -> None:
        if self.torque_on[k] == on:
            return
        a = self.actuator[k]
        self.model.actuator_gainprm[a, 0] = self.gain[k] if on else 0.0
        self.model.actuator_biasprm[a, :3] = self.bias[k] if on else 0.0
        self.torque_on[k] = on

    def _set_torque_limit(self, k: int, motor_torque) -> None:
        """Bounds the actuator's force to `motor_torque` N·m at the motor (joint side: times
        the gear ratio), or restores the model's own bound when it is None."""
        a = self.actuator[k]
        if motor_torque is None:
            self.model.actuator_forcelimited[a] = self.force_limited[k]
            self.model.actuator_forcerange[a] = self.force_range[k]
        else:
            bound = abs(float(motor_torque)) * abs(self.servos[k].gear_ratio)
            self.model.actuator_forcelimited[a] = 1
            self.model.actuator_forcerange[a] = [-bound, bound]

    def step(self, dt: float, inputs: list[dict]) -> None:
        """Applies the inputs and advances `dt` s (dt = 0: applies nothing, no step)."""
        if dt <= 0.0:
            return
        if len(inputs) != len(self.servos):
            raise ValueError(f"step request has {len(inputs)} inputs, the bus has {len(self.servos)} servos")
        goal = np.empty(len(self.servos))
        limit = np.zeros(len(self.servos))
        for k, (s, i) in enumerate(zip(self.servos, inputs)):
            self._set_torque(k, bool(i["torque_enabled"]))
            goal[k] = s.joint_of_motor(float(i["goal_position"]))
            limit[k] = float(i.get("profile_velocity", 0.0)) / abs(s.gear_ratio)
            self._set_torque_limit(k, i.get("torque_limit"))
        n = max(1, int(round(dt / self.model.opt.timestep)))
        h = dt / n
        for _ in range(n):
            ctrl = self.data.ctrl[self.actuator]
            delta = goal - ctrl
            bounded = limit > 0.0
            delta[bounded] = np.clip(delta[bounded], -limit[bounded] * h, limit[bounded] * h)
            self.data.ctrl[self.actuator] = ctrl + delta
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self.steps += 1

    def outputs(self) -> list[dict]:
        """Present position, velocity, torque per servo (motor side), voltage, temperature."""
        q = self.data.qpos[self.qadr]
        qd = self.data.qvel[self.dadr]
        tau = self.data.actuator_force[self.actuator]
        out = []
        for k, s in enumerate(self.servos):
            out.append(
                {
                    "position": s.motor_of_joint(float(q[k])),
                    "velocity": s.direction * float(qd[k]) * s.gear_ratio,
                    "torque": s.direction * float(tau[k]) / s.gear_ratio,
                    "voltage": self.voltage,
                    "temperature": 35.0,
                }
            )
        return out

    def imu(self) -> dict:
        """The trunk as an IMU at its frame's origin reads it: angular velocity (rad/s) and
        specific force (m/s², acceleration minus gravity: +g up at rest) in the trunk's frame, orientation
        (w, x, y, z) in the world. MuJoCo's body accelerations carry the reaction to gravity
        (`cacc` starts from −g at the world body), so the local linear acceleration of the
        trunk is the specific force an accelerometer measures."""
        m, d = self.model, self.data
        mujoco.mj_rnePostConstraint(m, d)
        velocity = np.zeros(6)
        acceleration = np.zeros(6)
        # mjOBJ_XBODY: at the body frame's origin, in its axes (mjOBJ_BODY is its centre of mass)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, self.trunk, velocity, 1)
        mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_XBODY, self.trunk, acceleration, 1)
        return {
            "angular_velocity": [float(v) for v in velocity[:3]],
            "specific_force": [float(v) for v in acceleration[3:]],
            "orientation": [float(v) for v in d.xquat[self.trunk]],
        }

    # -- contacts -------------------------------------------------------------------------

    def contacts_world(self) -> list[list[tuple[np.ndarray, float]]]:
        """Per channel: (world position, normal force N) of each foot–floor contact."""
        m, d = self.model, self.data
        per = [[] for _ in self.sole_body]
        for c in range(d.ncon):
            con = d.contact[c]
            g1, g2 = con.geom1, con.geom2
            if self.floor not in (g1, g2):
                continue
            other = g2 if g1 == self.floor else g1
            body = m.geom_bodyid[other]
            if body not in self.sole_body:
                continue
            mujoco.mj_contactForce(m, d, c, self._force)
            normal = float(self._force[0])
            if normal <= 0.0:
                continue
            per[self.sole_body.index(body)].append((con.pos.copy(), normal))
        return per

    def contacts_reply(self) -> list[dict]:
        """The StepReply `contacts`: points in each foot body's frame, ≤ 16 per channel."""
        reply = []
        for k, points in enumerate(self.contacts_world()):
            if not points:
                continue
            b = self.sole_body[k]
            p, r = self.data.xpos[b], self.data.xmat[b].reshape(3, 3)
            local = np.array([r.T @ (x - p) for x, _ in points])
            force = np.array([f for _, f in points])
            keep = geometry.reduce_points(np.column_stack([local, force]), MAX_CONTACTS_PER_CHANNEL)
            for row in keep:
                reply.append({"channel": k, "position": [float(v) for v in row[:3]], "force": float(row[3])})
        return reply

    # -- truth ----------------------------------------------------------------------------

    def com(self) -> np.ndarray:
        return self.data.subtree_com[self.root_body].copy()

    def trunk_tilt_height(self) -> tuple[float, float]:
        z = self.data.xmat[self.trunk].reshape(3, 3)[:, 2]
        return math.acos(max(-1.0, min(1.0, float(z[2])))), float(self.data.xpos[self.trunk][2])

    def site(self, name: str) -> np.ndarray:
        return self.data.site_xpos[self.sites[name]].copy()

    def truth(self) -> dict:
        """The state of this step, for the truth log (SI units, MuJoCo world frame)."""
        com = self.com()
        points = [x for channel in self.contacts_world() for x, _ in channel]
        hull = geometry.convex_hull(np.array([p[:2] for p in points])) if points else np.zeros((0, 2))
        margin = geometry.signed_margin(hull, com[:2])
        tilt, height = self.trunk_tilt_height()
        q = self.data.qpos[self.qadr]
        ctrl = self.data.ctrl[self.actuator]
        return {
            "step": self.steps,
            "time": float(self.data.time),
            "com": com.tolist(),
            "contacts": len(points),
            "contacts_per_foot": [len(c) for c in self.contacts_world()],
            "hull": hull.tolist(),
            "margin": margin if math.isfinite(margin) else None,
            "tilt": tilt,
            "height": height,
            "sites": {name: self.site(name).tolist() for name in self.sites},
            "sole_poses": [
                {"position": self.data.xpos[b].tolist(), "rotation": self.data.xmat[b].reshape(3, 3).tolist()}
                for b in self.sole_body
            ],
            "q": {s.joint: float(q[k]) for k, s in enumerate(self.servos)},
            "sag": {s.joint: float(ctrl[k] - q[k]) for k, s in enumerate(self.servos) if self.torque_on[k]},
        }
