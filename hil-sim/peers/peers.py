"""PlaCo, mink and Pink on aplomb's OP3 peer task; prints one comparison table.

The task (start posture, hand target, CoM and foot placements) is read from the JSON of
aplomb's `peer_task` example, so every solver gets the same numbers; each peer's own forward
kinematics of the start posture is checked against aplomb's to 1e-6 m before it runs.

Each peer solves, per iteration, one QP in its idiomatic formulation on the floating-base
model (both feet are equality constraints — PlaCo "hard" frame tasks, mink and Pink
`constraints=` — the CoM x, y and the hand position are weighted costs, and posture
regularisation towards the start posture has weight 1e-3), then integrates the full step
(dt = 1) and updates its kinematics. Each peer also runs with the other library's weight
convention (PlaCo weighs ‖e‖² by `weight`, mink and Pink by cost²) unless --no-equivalents.

Times come in interleaved rounds: every round times each solver once (the median over
--runs 10-iteration runs from the same start, the reset excluded; aplomb's by its own
binary, ten times as many runs) and, with --tick, --ticks consecutive `Controller::tick`s of
the tick bench, the order rotated from round to round, so that the load of a shared machine
falls on all of them alike. The table gives the median over the rounds and its [min, max];
each ratio is taken within a round first.

    python peers.py PEER_TASK_BINARY [--tick TICK_BENCH_BINARY] [--rounds R] [--runs N]
        [--ticks N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[3] / "shared" / "models" / "robotis_op3"
URDF = SHARED / "urdf" / "robotis_op3.urdf"
MJCF = SHARED / "bench" / "op3_bench.xml"

ITERATIONS = 10
# initial torso pose: MJCF body_link pos="0 0 0.3", identity orientation
BASE_POSITION = np.array([0.0, 0.0, 0.3])
# weights of the peers' objective, per each library's own API ("cost" in mink/Pink, the
# objective is ‖cost·e‖²; "weight" in PlaCo)
POSTURE_WEIGHT = 1e-3
HAND_WEIGHT = 1.0
COM_WEIGHT = 1.0
AGREE = 1e-6  # m, start placements must agree this well across models


class Problem:
    """The task as aplomb printed it."""

    def __init__(self, ap: dict):
        self.joints = ap["joints"]
        self.q_start = dict(zip(self.joints, ap["q_start"]))
        self.hand_start = np.array(ap["hand_start"])
        self.hand_target = np.array(ap["hand_target"])
        self.com_start = np.array(ap["com_start"])
        self.left = (np.array(ap["left_foot_start"]["rotation"]), np.array(ap["left_foot_start"]["position"]))
        self.right = (np.array(ap["right_foot_start"]["rotation"]), np.array(ap["right_foot_start"]["position"]))

    def pose(self, foot) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = foot
        return t

    def posture_distance(self, q: dict) -> float:
        """‖q − q_start‖ over the 20 joints, rad."""
        return math.sqrt(sum((q[n] - self.q_start[n]) ** 2 for n in self.joints))

    def errors(self, hand, com, left, right) -> dict:
        """Errors from world placements (hand position, CoM, (R, p) of each foot)."""

        def angle(r0, r):
            c = (np.trace(r0.T @ r) - 1.0) / 2.0
            return math.acos(max(-1.0, min(1.0, c)))

        return {
            "hand_error": float(np.linalg.norm(hand - self.hand_target)),
            "com_xy_error": float(np.linalg.norm((com - self.com_start)[:2])),
            "left_foot_error": float(np.linalg.norm(left[1] - self.left[1])),
            "left_foot_angle": angle(self.left[0], left[0]),
            "right_foot_error": float(np.linalg.norm(right[1] - self.right[1])),
            "right_foot_angle": angle(self.right[0], right[0]),
        }

    def check_start(self, name: str, e: dict, hand) -> float:
        """The peer's start placements must be aplomb's."""
        d = float(np.linalg.norm(np.asarray(hand) - self.hand_start))
        worst = max(d, e["left_foot_error"], e["right_foot_error"], abs(e["com_xy_error"]))
        if worst > AGREE or e["left_foot_angle"] > AGREE or e["right_foot_angle"] > AGREE:
            raise SystemExit(f"{name}: start placements differ from aplomb's: hand {d:.3e} m, {e}")
        print(f"{name}: start agrees with aplomb (hand {d:.1e} m, worst placement {worst:.1e} m)", file=sys.stderr)
        return d


def time_runs(reset, iterate, runs: int) -> float:
    """Median wall time per iteration over `runs` 10-iteration runs (reset not timed)."""
    times = []
    for r in range(runs + runs // 10):
        reset()
        t = time.perf_counter()
        for _ in range(ITERATIONS):
            iterate()
        dt = time.perf_counter() - t
        if r >= runs // 10:
            times.append(dt / ITERATIONS)
    return statistics.median(times)


def trace(reset, iterate, measure) -> list[dict]:
    reset()
    out = []
    for k in range(1, ITERATIONS + 1):
        iterate()
        e = measure()
        e["k"] = k
        out.append(e)
    return out


def pin_q(model, p: Problem):
    import pinocchio as pin

    q = pin.neutral(model)
    q[:3] = BASE_POSITION
    q[3:7] = [0.0, 0.0, 0.0, 1.0]
    for name, value in p.q_start.items():
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


def run_placo(p: Problem, posture_weight: float) -> dict:
    import placo

    robot = placo.RobotWrapper(str(URDF), placo.Flags.ignore_collisions)
    q0 = pin_q(robot.model, p)
    robot.state.q = q0.copy()
    robot.update_kinematics()
    solver = placo.KinematicsSolver(robot)
    solver.mask_fbase(False)
    left = solver.add_frame_task("l_ank_roll_link", p.pose(p.left))
    left.configure("left_foot", "hard", 1.0, 1.0)
    right = solver.add_frame_task("r_ank_roll_link", p.pose(p.right))
    right.configure("right_foot", "hard", 1.0, 1.0)
    com = solver.add_com_task(p.com_start)
    com.configure("com", "soft", COM_WEIGHT)
    com.mask.set_axises("xy")
    hand = solver.add_position_task("r_hand", p.hand_target)
    hand.configure("hand", "soft", HAND_WEIGHT)
    posture = solver.add_joints_task()
    posture.set_joints(dict(p.q_start))
    posture.configure("posture", "soft", posture_weight)

    def reset():
        robot.state.q = q0.copy()
        robot.update_kinematics()

    def iterate():
        solver.solve(True)
        robot.update_kinematics()

    def measure():
        f = lambda n: (robot.get_T_world_frame(n)[:3, :3], robot.get_T_world_frame(n)[:3, 3])
        return p.errors(robot.get_T_world_frame("r_hand")[:3, 3], robot.com_world(), f("l_ank_roll_link"), f("r_ank_roll_link"))

    reset()
    p.check_start("placo", measure(), robot.get_T_world_frame("r_hand")[:3, 3])
    t = trace(reset, iterate, measure)
    qf = {n: robot.get_joint(n) for n in p.joints}
    return {"trace": t, "posture_distance": p.posture_distance(qf), "timer": lambda runs: 1e6 * time_runs(reset, iterate, runs)}


def run_pink(p: Problem, posture_weight: float) -> dict:
    import pinocchio as pin
    import pink
    from pink.tasks import ComTask, FrameTask, PostureTask

    model = pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())
    data = model.createData()
    q0 = pin_q(model, p)
    conf = pink.Configuration(model, data, q0.copy())
    left = FrameTask("l_ank_roll_link", position_cost=1.0, orientation_cost=1.0)
    left.set_target(pin.SE3(p.left[0], p.left[1]))
    right = FrameTask("r_ank_roll_link", position_cost=1.0, orientation_cost=1.0)
    right.set_target(pin.SE3(p.right[0], p.right[1]))
    com = ComTask(cost=[COM_WEIGHT, COM_WEIGHT, 0.0])
    com.set_target(p.com_start)
    hand = FrameTask("r_hand", position_cost=HAND_WEIGHT, orientation_cost=0.0)
    # the target keeps the hand's start rotation: the task error is the linear part of the
    # SE(3) log, which an unrelated target rotation would couple to the rotation error
    hand_rotation = conf.get_transform_frame_to_world("r_hand").rotation.copy()
    hand.set_target(pin.SE3(hand_rotation, p.hand_target))
    posture = PostureTask(cost=posture_weight)
    posture.set_target(q0)
    tasks = [com, hand, posture]

    def reset():
        conf.update(q0.copy())

    def iterate():
        v = pink.solve_ik(conf, tasks, 1.0, solver="daqp", constraints=[left, right], safety_break=False)
        conf.integrate_inplace(v, 1.0)

    def measure():
        f = lambda n: (conf.get_transform_frame_to_world(n).rotation, conf.get_transform_frame_to_world(n).translation)
        c = pin.centerOfMass(model, data, conf.q)
        return p.errors(f("r_hand")[1], c, f("l_ank_roll_link"), f("r_ank_roll_link"))

    reset()
    p.check_start("pink", measure(), conf.get_transform_frame_to_world("r_hand").translation)
    t = trace(reset, iterate, measure)
    qf = {n: conf.q[model.joints[model.getJointId(n)].idx_q] for n in p.joints}
    return {"trace": t, "posture_distance": p.posture_distance(qf), "timer": lambda runs: 1e6 * time_runs(reset, iterate, runs)}


def run_mink(p: Problem, posture_weight: float) -> dict:
    import mujoco
    import mink

    model = mujoco.MjModel.from_xml_path(str(MJCF))
    q0 = np.zeros(model.nq)
    q0[:3] = BASE_POSITION
    q0[3:7] = [1.0, 0.0, 0.0, 0.0]
    for name, value in p.q_start.items():
        q0[model.joint(name).qposadr[0]] = value
    conf = mink.Configuration(model, q0.copy())
    left = mink.FrameTask("l_foot", "site", position_cost=1.0, orientation_cost=1.0)
    left.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(p.left[0]), p.left[1]))
    right = mink.FrameTask("r_foot", "site", position_cost=1.0, orientation_cost=1.0)
    right.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(p.right[0]), p.right[1]))
    com = mink.ComTask(cost=[COM_WEIGHT, COM_WEIGHT, 0.0])
    com.set_target(p.com_start)
    hand = mink.FrameTask("r_hand", "site", position_cost=HAND_WEIGHT, orientation_cost=0.0)
    # the hand's start rotation, as for Pink
    hand_rotation = conf.get_transform_frame_to_world("r_hand", "site").rotation()
    hand.set_target(mink.SE3.from_rotation_and_translation(hand_rotation, p.hand_target))
    posture = mink.PostureTask(model, cost=posture_weight)
    posture.set_target(q0)
    tasks = [com, hand, posture]
    limits = [mink.ConfigurationLimit(model)]  # built once, as mink's examples do

    def reset():
        conf.update(q0.copy())

    def iterate():
        v = mink.solve_ik(conf, tasks, 1.0, solver="daqp", limits=limits, constraints=[left, right])
        conf.integrate_inplace(v, 1.0)

    def measure():
        d = conf.data
        f = lambda n: (d.site(n).xmat.reshape(3, 3).copy(), d.site(n).xpos.copy())
        return p.errors(d.site("r_hand").xpos.copy(), d.subtree_com[1].copy(), f("l_foot"), f("r_foot"))

    reset()
    p.check_start("mink", measure(), conf.data.site("r_hand").xpos)
    t = trace(reset, iterate, measure)
    qf = {n: conf.q[model.joint(n).qposadr[0]] for n in p.joints}
    return {"trace": t, "posture_distance": p.posture_distance(qf), "timer": lambda runs: 1e6 * time_runs(reset, iterate, runs)}


def first_below(trace: list[dict], bound: float) -> str:
    for e in trace:
        if e["hand_error"] < bound:
            return str(e["k"])
    return "> 10"


def spread(values: list[float], digits: int = 1) -> str:
    """Median and [min, max] of one figure over the rounds."""
    return f"{statistics.median(values):.{digits}f} [{min(values):.{digits}f}, {max(values):.{digits}f}]"


def row(name: str, result: dict) -> str:
    t = result["trace"]
    last = t[-1]
    final = max(last["left_foot_error"], last["right_foot_error"])
    worst = max(max(e["left_foot_error"], e["right_foot_error"]) for e in t)
    angle = max(max(e["left_foot_angle"], e.get("right_foot_angle", 0.0)) for e in t)
    return (
        f"| {name} | {spread(result['us'])} | {first_below(t, 1e-3)} | {first_below(t, 1e-4)} | "
        f"{last['hand_error'] * 1e3:.4f} | {last['com_xy_error'] * 1e3:.4f} | {final * 1e6:.3f} | "
        f"{worst * 1e3:.2f} / {angle * 1e3:.2f} | {result['posture_distance']:.4f} |"
    )


def run_json(command: list[str], env: dict | None = None) -> dict:
    """Runs an aplomb timing binary and returns the JSON it prints (its last line for the tick)."""
    out = subprocess.run(command, check=True, capture_output=True, text=True, env={**os.environ, **(env or {})})
    text = out.stdout.strip()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return json.loads(text.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("peer_task", help="the binary of `cargo build --release -p aplomb-ik --example peer_task`")
    ap.add_argument("--tick", help="the binary of the tick bench (crates/runtime/benches/tick.rs), for the tick row")
    ap.add_argument("--rounds", type=int, default=7, help="rounds; each times every solver once, in rotated order")
    ap.add_argument("--runs", type=int, default=100, help="timed 10-iteration runs per peer and round (aplomb: 10×)")
    ap.add_argument("--ticks", type=int, default=5000, help="ticks timed per round")
    ap.add_argument("--json", help="write every trace and every round's time here")
    ap.add_argument("--no-equivalents", action="store_true", help="skip the rows with the other library's weight convention")
    args = ap.parse_args()
    # aplomb's variants: peer_task's default posture gain, a tenth of it, none
    variants = [[], ["--posture-gain", "0.05"], ["--posture-gain", "0"]]
    reference = None
    results = {}
    for extra in variants:
        a = run_json([args.peer_task, "--runs", str(10 * args.runs), *extra])
        if reference is None:
            reference, problem = a, Problem(a)
        elif a["q_start"] != reference["q_start"] or a["hand_target"] != reference["hand_target"]:
            raise SystemExit(f"peer_task {' '.join(extra)}: not the same task")
        gain = a["posture_gain"]
        name = f"aplomb, posture gain {gain:g} in the null space" if gain > 0 else "aplomb, no posture behaviour"
        qf = dict(zip(a["joints"], a["q_final"]))
        timer = lambda runs, extra=extra: run_json([args.peer_task, "--runs", str(10 * runs), *extra])["us_per_iteration"]
        results[name] = {"trace": a["iterations"], "posture_distance": problem.posture_distance(qf), "timer": timer}
    ours_name = next(iter(results))
    w, w2, root = POSTURE_WEIGHT, POSTURE_WEIGHT**2, math.sqrt(POSTURE_WEIGHT)
    results |= {
        f"PlaCo, posture weight {w:g}": run_placo(problem, w),
        f"Pink + daqp, posture cost {w:g}": run_pink(problem, w),
        f"mink + daqp, posture cost {w:g}": run_mink(problem, w),
    }
    if not args.no_equivalents:
        # PlaCo weighs ‖e‖² by `weight`, mink and Pink by cost²: the same objective both ways
        results[f"PlaCo, posture weight {w2:g} (= cost {w:g})"] = run_placo(problem, w2)
        results[f"Pink + daqp, posture cost {root:.4g} (= weight {w:g})"] = run_pink(problem, root)
        results[f"mink + daqp, posture cost {root:.4g} (= weight {w:g})"] = run_mink(problem, root)
    names = list(results)
    for r in results.values():
        r["us"] = []
    tick = {"p50": [], "p99": [], "runs": []}
    # the rounds: every solver (and the tick) once per round, the order rotated each round so
    # that a shared machine's load falls on all of them alike
    order = names + (["tick"] if args.tick else [])
    for k in range(args.rounds):
        shift = k % len(order)
        for name in order[shift:] + order[:shift]:
            if name == "tick":
                t = run_json([args.tick], {"APLOMB_TICK_LOOP": str(args.ticks)})
                tick["p50"].append(t["tick_us_p50"])
                tick["p99"].append(t["tick_us_p99"])
                tick["runs"].append(t)
            else:
                results[name]["us"].append(results[name]["timer"](args.runs))
        print(f"peers: round {k + 1} of {args.rounds} done", file=sys.stderr)
    print(
        f"OP3 task: right foot fixed, left foot 6-D, CoM xy, r_hand to start + {reference['hand_offset']} m "
        f"({np.linalg.norm(reference['hand_offset']) * 1e3:.1f} mm), posture weight {POSTURE_WEIGHT:g}; "
        f"{args.rounds} interleaved rounds, median [min, max] over the rounds"
    )
    print()
    print(
        "| solver | µs / iteration | iterations to hand < 1 mm | to < 0.1 mm | hand error after 10 (mm) "
        "| CoM xy error after 10 (mm) | foot drift after 10 (µm) | worst foot drift in the 10 (mm / mrad) | ‖q − q_start‖ after 10 (rad) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        print(row(name, results[name]))
    # ratios within each round (both figures from the same round), then over the rounds;
    # against both PlaCo rows (its own weight convention, and the objective of mink and Pink)
    ours = results[ours_name]["us"]
    placos = [name for name in names if name.startswith("PlaCo")]
    print()
    print(f"| ratio (same round) | median [min, max] over {args.rounds} rounds |")
    print("|---|---|")
    for placo_name in placos:
        theirs = results[placo_name]["us"]
        print(f"| one aplomb iteration / one iteration of {placo_name} | {spread([a / b for a, b in zip(ours, theirs)], 3)} |")
        if args.tick:
            for p in ("p50", "p99"):
                ratios = [a / b for a, b in zip(tick[p], theirs)]
                print(f"| one OP3 Controller::tick ({p}) / one iteration of {placo_name} | {spread(ratios, 3)} |")
    for name in names[len(variants):]:
        if name not in placos:
            print(f"| {name} / aplomb iteration | {spread([b / a for a, b in zip(ours, results[name]['us'])], 1)} |")
    if args.tick:
        print()
        print(
            f"Controller::tick (crates/runtime/benches/tick.rs: configs/op3.yaml double support, a moving reach, "
            f"guard, sag compensation, measured contacts), {args.ticks} ticks per round: "
            f"p50 {spread(tick['p50'], 2)} µs, p99 {spread(tick['p99'], 2)} µs"
        )
    if args.json:
        for r in results.values():
            del r["timer"]
        Path(args.json).write_text(json.dumps({"solvers": results, "tick": tick}, indent=1))


if __name__ == "__main__":
    main()
