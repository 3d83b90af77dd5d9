"""The report of one hil-sim run: MuJoCo's truth beside aplomb's estimate.

Alignment: the emulator's first lock-step request (dt = 0) gives the state before any write
(`truth[0]`); the plant steps once per group write. The controller makes d writes at start-up
before its first tick's read (d = 2 with this build), then about one per tick, so telemetry
record k (tick k) read about `truth[k + d]`. `Aligned.of` finds the pairing (a monotone path
of least joint-angle mismatch); `check_alignment` proves it from the data: the joint angles
the controller measured equal MuJoCo's to within the encoder's quantisation (≤ 1 pulse).

The controller's world frame is the robot file's frame with the soles on z = 0 at the rest
posture; the plant starts MuJoCo settled exactly there, so both frames coincide at the start
(and stay so while the feet neither slip nor roll; `hand_error` also gives the error in the
frame of the stance foot, which does not need that).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np

from .mujoco_plant import RAD_PER_PULSE

ACTIVE = ("soft-start", "running")


@dataclasses.dataclass
class Aligned:
    """Telemetry records and the MuJoCo state each one read."""

    telemetry: list[dict]
    truth: list[dict]

    offset: int = 0
    index: list[int] = dataclasses.field(default_factory=list)

    @classmethod
    def of(cls, telemetry: list[dict], truth: list[dict], window: int = 6) -> "Aligned":
        """Pairs each tick with the MuJoCo state it read. The plant steps once per group write:
        d writes at start-up come before the first tick's read (d = 2 with this build), then
        about one per tick: a tick whose reads time out on this loaded machine may not write,
        and writes held up behind a slow plant step can be served back to back. So the state
        index j_k of tick k never decreases and mostly grows by one. The pairing is the
        monotone path (steps of 0 to `window` states per tick) of least total joint-angle
        mismatch beyond one encoder pulse, found by dynamic programming over every tick; a
        tick that read no joint costs nothing anywhere, and steps other than one cost a
        little, which decides where the robot stands still. `check_alignment` then proves
        the pairing from the data."""
        if not telemetry or not truth:
            return cls([], [], 0, [])
        names = list(truth[0]["q"])
        actual = np.array([[s["q"][n] for n in names] for s in truth])
        ticks, states = len(telemetry), len(truth)
        step_cost = np.array([0.2] + [0.0] + [0.2 * (s - 1) for s in range(2, window + 1)])
        total = np.full(states, np.inf)
        back = np.zeros((ticks, states), dtype=np.int8)
        for k, record in enumerate(telemetry):
            failed = record.get("joint_errors") or {}
            read = [c for c, n in enumerate(names) if n in record["q_measured"] and n not in failed]
            if read:
                q = np.array([record["q_measured"][names[c]] for c in read])
                cost = np.maximum(np.abs(actual[:, read] - q).max(axis=1) / RAD_PER_PULSE - 1.0, 0.0)
            else:
                cost = np.zeros(states)
            if k == 0:
                # the first read follows d start-up writes, d ≤ window
                start = np.full(states, np.inf)
                start[: window + 1] = 0.2 * np.abs(np.arange(min(window + 1, states)) - 2)
                total = cost + start
                continue
            best = np.full(states, np.inf)
            for s in range(window + 1):
                shifted = np.full(states, np.inf)
                shifted[s:] = total[: states - s] + step_cost[s]
                better = shifted < best
                best[better] = shifted[better]
                back[k][better] = s
            total = best + cost
        # the last tick may have read any state; walk back
        index = [int(np.argmin(total))]
        for k in range(ticks - 1, 0, -1):
            index.append(index[-1] - int(back[k][index[-1]]))
        index.reverse()
        return cls(list(telemetry), [truth[j] for j in index], index[0], index)

    def active(self) -> list[int]:
        """Ticks while the controller drives (soft start and running, before the stop ramp)."""
        return [k for k, r in enumerate(self.telemetry) if r["mode"] in ACTIVE]

    def check_alignment(self, until: float | None = None) -> tuple[float, int]:
        """(largest |q_measured − MuJoCo q| in encoder pulses, ticks left out) over the active
        ticks, up to MuJoCo time `until` (a fall: a falling robot's joints move many pulses in
        one step, and nothing after it is reported). Left out: ticks with a failed read and the
        two after one (a reply that missed its timeout can arrive during the next read and mix
        two states)."""
        worst, left_out = 0.0, 0
        recent_error = -10
        for k in range(len(self.telemetry)):
            if self.telemetry[k].get("joint_errors"):
                recent_error = k
            if self.telemetry[k]["mode"] not in ACTIVE:
                continue
            if until is not None and self.truth[k]["time"] >= until:
                break
            if k - recent_error <= 2:
                left_out += 1
                continue
            measured, actual = self.telemetry[k]["q_measured"], self.truth[k]["q"]
            for joint, q in measured.items():
                worst = max(worst, abs(q - actual[joint]) / RAD_PER_PULSE)
        return worst, left_out

    def index_at(self, time: float) -> int:
        """The last tick whose controller time is ≤ `time`."""
        best = 0
        for k, r in enumerate(self.telemetry):
            if r["time"] <= time:
                best = k
        return best


def _rigid(pose):
    return np.array(pose["position"]), np.array(pose["rotation"])


def hand_error(aligned: Aligned, k: int, effector: str, root_channel: int, root_pose0) -> dict:
    """Distance of the effector's target (controller frame) to the effector in MuJoCo, at tick
    k: in MuJoCo's world frame, and through the stance foot (the target carried by the MuJoCo
    root foot's displacement since the start), plus aplomb's own estimate."""
    record, state = aligned.telemetry[k], aligned.truth[k]
    if effector not in record.get("targets", {}):
        return {"effector": effector, "tick": k, "time": record["time"], "error_world": None, "error_root_foot": None}
    target = np.array(record["targets"][effector], dtype=float)
    mj = np.array(state["sites"][effector])
    p, r = _rigid(state["sole_poses"][root_channel])
    p0, r0 = root_pose0
    in_root = r0 @ (r.T @ (mj - p)) + p0
    return {
        "effector": effector,
        "tick": k,
        "time": record["time"],
        "target": target.tolist(),
        "mujoco": mj.tolist(),
        "error_world": float(np.linalg.norm(mj - target)),
        "error_root_foot": float(np.linalg.norm(in_root - target)),
        "error_aplomb": float(record["reach_error"][effector]) if record["reach_error"].get(effector) is not None else None,
    }


def margins(aligned: Aligned, ticks: list[int]) -> dict:
    """MuJoCo's and aplomb's margins over `ticks` (m): minima, the largest difference."""
    mj = [aligned.truth[k]["margin"] for k in ticks]
    ap = [aligned.telemetry[k]["margin"] for k in ticks]
    pairs = [(a, m) for a, m in zip(ap, mj) if a is not None and m is not None]
    diff = [abs(a - m) for a, m in pairs]
    worst = int(np.argmax(diff)) if diff else None
    return {
        "ticks": len(ticks),
        "min_mujoco": min((m for m in mj if m is not None), default=None),
        "min_aplomb": min((a for a in ap if a is not None), default=None),
        "max_difference": max(diff) if diff else None,
        "max_difference_tick": ticks[worst] if worst is not None else None,
        "mujoco_without_contacts": sum(m is None for m in mj),
    }


def sag(aligned: Aligned, ticks: list[int]) -> dict:
    """Joint sag (MuJoCo actuator goal − actual angle) over `ticks`: the largest per joint, rad."""
    worst: dict[str, float] = {}
    for k in ticks:
        for joint, v in aligned.truth[k]["sag"].items():
            if abs(v) > abs(worst.get(joint, 0.0)):
                worst[joint] = v
    return dict(sorted(worst.items(), key=lambda kv: -abs(kv[1])))


def negative_run(aligned: Aligned, ticks: list[int], period: float, key: str = "margin") -> float:
    """Longest time aplomb's margin (`key`: `margin`, static, or `xcom_margin`, of the
    extrapolated CoM) stays below 0 over consecutive `ticks`, s: from the first negative tick
    of a run to the last, plus one period (the controller's clock, so a skipped cycle inside a
    run counts for the time it lasted)."""
    longest, start, last = 0.0, None, None
    for k in ticks:
        m = aligned.telemetry[k].get(key)
        t = aligned.telemetry[k]["time"]
        if m is not None and m < 0.0:
            start = t if start is None else start
            last = t
            longest = max(longest, last - start + period)
        else:
            start = None
    return longest


def svg_margins(path: pathlib.Path, title: str, aligned: Aligned, fall_time: float | None = None) -> None:
    """MuJoCo's margin and aplomb's over MuJoCo time, mm, as an SVG line chart."""
    t = [s["time"] for s in aligned.truth]
    series = [
        ("MuJoCo (contacts)", "#d62728", [s["margin"] for s in aligned.truth]),
        ("aplomb (estimate)", "#1f77b4", [r["margin"] for r in aligned.telemetry]),
    ]
    w, h, left, right, top, bottom = 820, 360, 70, 20, 40, 50
    values = [v * 1e3 for _, _, vs in series for v in vs if v is not None and math.isfinite(v)]
    lo, hi = min(values + [0.0]), max(values + [1.0])
    lo, hi = lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)
    t0, t1 = (t[0], t[-1]) if len(t) > 1 else (0.0, 1.0)
    t1 = t1 if t1 > t0 else t0 + 1.0

    def px(x):
        return left + (x - t0) / (t1 - t0) * (w - left - right)

    def py(y):
        return top + (hi - y) / (hi - lo) * (h - top - bottom)

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
        f'<rect width="{w}" height="{h}" fill="white"/>',
        f'<text x="{w / 2}" y="22" font-size="15" text-anchor="middle">{title}</text>',
        f'<rect x="{left}" y="{top}" width="{w - left - right}" height="{h - top - bottom}" fill="none" stroke="black"/>',
        f'<line x1="{left}" x2="{w - right}" y1="{py(0):.1f}" y2="{py(0):.1f}" stroke="#555" stroke-dasharray="6 4"/>',
        f'<text x="{w / 2}" y="{h - 12}" text-anchor="middle">MuJoCo time (s)</text>',
        f'<text transform="translate(16 {h / 2}) rotate(-90)" text-anchor="middle">margin (mm)</text>',
    ]
    for k in range(6):
        yv = lo + k * (hi - lo) / 5
        xv = t0 + k * (t1 - t0) / 5
        out.append(f'<text x="{left - 6}" y="{py(yv) + 4:.1f}" text-anchor="end">{yv:.0f}</text>')
        out.append(f'<text x="{px(xv):.1f}" y="{h - bottom + 16}" text-anchor="middle">{xv:.1f}</text>')
    if fall_time is not None:
        out.append(f'<line x1="{px(fall_time):.1f}" x2="{px(fall_time):.1f}" y1="{top}" y2="{h - bottom}" stroke="#000"/>')
        out.append(f'<text x="{px(fall_time) + 4:.1f}" y="{top + 14}">fall</text>')
    for n, (name, colour, vs) in enumerate(series):
        d, pen = [], "M"
        for x, v in zip(t, vs):
            if v is None or not math.isfinite(v):
                pen = "M"
                continue
            d.append(f"{pen}{px(x):.1f},{py(v * 1e3):.1f}")
            pen = "L"
        out.append(f'<path d="{" ".join(d)}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
        out.append(f'<text x="{left + 10}" y="{top + 16 + 16 * n}" fill="{colour}">{name}</text>')
    out.append("</svg>")
    path.write_text("\n".join(out) + "\n")


def write(path: pathlib.Path, report: dict) -> None:
    path.write_text(json.dumps(report, indent=2) + "\n")


ROOT_CHANNEL = {"double": "right", "right": "right", "left": "left"}


def analyse(result, checkpoints=(), sole_names=("left", "right"), sole_pose0=None, period: float = 0.01) -> dict:
    """The report of a run (`plant.run.RunResult`): alignment, margins over the active ticks,
    fall, hand errors at `checkpoints` [(label, controller time, effector)], sag."""
    aligned = Aligned.of(result.telemetry, result.truth)
    active = aligned.active()
    fall = result.fall
    upright = [k for k in active if fall.time is None or aligned.truth[k]["time"] < fall.time]
    report = {
        "scenario": str(result.out.name),
        "ticks": len(result.telemetry),
        "plant_steps": len(result.truth) - 1,
        "alignment_pulses": aligned.check_alignment(fall.time)[0],
        "alignment_ticks_left_out": aligned.check_alignment(fall.time)[1],
        "alignment_offset": aligned.offset,
        "ticks_with_read_errors": sum(bool(r.get("joint_errors")) for r in aligned.telemetry),
        "measured_contacts_board": result.measured_contacts_board,
        "measured_contacts_used": any(r.get("measured_contacts") for r in result.telemetry),
        "settle_error_rad": result.settle_error,
        "controller": {k: result.summary.get(k) for k in ("ticks", "skipped", "overruns", "compute")},
        "fall": {"time": fall.time, "reason": fall.reason},
        "margins": margins(aligned, upright),
        "margins_active": margins(aligned, active),
        "negative_margin_s": negative_run(aligned, active, period),
        "negative_xcom_margin_s": negative_run(aligned, active, period, "xcom_margin"),
        "guard_engagements": sum(
            1 for k in active for e in aligned.telemetry[k].get("events", []) if e.get("kind") == "guard_engaged"
        ),
        "min_xcom_margin": min(
            (aligned.telemetry[k]["xcom_margin"] for k in upright if aligned.telemetry[k].get("xcom_margin") is not None),
            default=None,
        ),
        "guard_engaged": any(aligned.telemetry[k]["guard"] for k in active),
        "hand": [],
        "sag_max_rad": sag(aligned, active),
    }
    if active:
        report["max_tilt_deg"] = max(math.degrees(aligned.truth[k]["tilt"]) for k in active)
        report["min_height"] = min(aligned.truth[k]["height"] for k in active)
    for label, time, effector in checkpoints:
        k = aligned.index_at(time)
        stance = result.telemetry[k]["stance"]
        stance = ["double", "right", "left"][stance] if isinstance(stance, int) else stance
        channel = list(sole_names).index(ROOT_CHANNEL[stance])
        e = hand_error(aligned, k, effector, channel, sole_pose0[channel])
        e["label"] = label
        report["hand"].append(e)
    return report


def run_and_report(config, checkpoints=(), title: str | None = None) -> dict:
    """Runs `config` (`plant.run.RunConfig`) and writes `report.json` and `margin.svg` into
    its folder; returns the report (with `out` and `result` for the caller)."""
    from . import run as hil

    result = hil.run(config)
    report = analyse(result, checkpoints, result.sole_names, result.sole_pose0, 1.0 / config.rate)
    report["attempts"] = result.attempts
    report["scenario_file"] = str(config.scenario)
    write(config.out / "report.json", report)
    svg_margins(
        config.out / "margin.svg",
        title or f"{config.scenario.stem}: MuJoCo's contact margin and aplomb's estimate",
        Aligned.of(result.telemetry, result.truth),
        result.fall.time,
    )
    report["result"] = result
    return report
