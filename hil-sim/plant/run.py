"""One hardware-in-the-loop run: the unmodified `aplomb run --backend dynamixel` against the
Dynamixel emulator in lock-step with MuJoCo.

    robot file ──(one bus + contact_sensors)──► variant.yaml ──aplomb export──► robot.xml
    aplomb-dxl-emulator --bus IDS --lockstep DT --lockstep-clock timed [--contact-sensor ID] [--opencr]   (pty + JSON lines)
    aplomb run variant.yaml --backend dynamixel --port BUS=PTY --rate HZ --scenario FILE
    this process: StepRequest line → MuJoCo steps DT → StepReply line (+ contacts), truth log

Files written to the run folder: `robot.yaml` (the variant), `robot.xml` (aplomb's export),
`truth.jsonl` (one MuJoCo state per lock-step), `aplomb/` (the controller's report folder:
telemetry.jsonl, summary.json), `aplomb.log` and `emulator.log` (their stderr).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import re
import shutil
import queue
import subprocess
import threading
import time

from .mujoco_plant import FallDetector, MujocoPlant, ServoMap

SENSOR_ID = 200
OPENCR_ID = 200  # the OP3's OpenCR; with it on the bus the foot-sensor board moves to OPENCR_SENSOR_ID
OPENCR_SENSOR_ID = 201
BUS = "dxl"  # the one bus of configs/op3.yaml, as the OP3 ships


@dataclasses.dataclass
class RobotFile:
    """What the plant needs of a robot file (read with a small parser: the venv has no YAML)."""

    text: str
    trunk: str
    servos: list[ServoMap]
    soles: list[tuple[str, str]]

    @classmethod
    def read(cls, path: pathlib.Path) -> "RobotFile":
        text = path.read_text()
        links = re.search(r"^links:\s*\n\s+(\w+):", text, re.M)
        if not links:
            raise ValueError(f"{path}: no `links:` mapping")
        servos = []
        for m in re.finditer(r"^\s+(\w+):\s*\{([^}]*backend:\s*dynamixel[^}]*)\}", text, re.M):
            fields = dict(kv.split(":", 1) for kv in m.group(2).split(",") if ":" in kv)
            fields = {k.strip(): v.strip() for k, v in fields.items()}
            zero = 2048.0 + float(fields.get("zero_offset", 0.0)) * 4096.0 / (2.0 * math.pi)
            servos.append(
                ServoMap(
                    id=int(fields["id"]),
                    joint=m.group(1),
                    zero_pulses=round(zero),
                    direction=-1.0 if float(fields.get("direction", 1)) < 0 else 1.0,
                    gear_ratio=float(fields.get("gear_ratio", 1.0)),
                )
            )
        if not servos:
            raise ValueError(f"{path}: no Dynamixel servos")
        servos.sort(key=lambda s: s.id)
        soles = re.findall(r"^\s+-\s*\{name:\s*(\w+),\s*body:\s*(\w+)", text, re.M)
        return cls(text=text, trunk=links.group(1), servos=servos, soles=soles)

    def one_bus_variant(self, with_sensor: bool, sensor_id: int = SENSOR_ID) -> str:
        """Every servo on bus `dxl` (the robot file's OpenCR stays on it), plus the foot-sensor
        board (id `sensor_id`) when asked."""
        text = re.sub(r"bus:\s*\w+", f"bus: {BUS}", self.text)
        if with_sensor:
            soles = ", ".join(name for name, _ in self.soles)
            text += (
                "\ncontact_sensors:\n"
                f"  - {{name: feet, backend: dynamixel, bus: {BUS}, id: {sensor_id}, soles: [{soles}]}}\n"
            )
        return text


@dataclasses.dataclass
class RunConfig:
    """How to run one scenario."""

    scenario: pathlib.Path
    out: pathlib.Path
    aplomb: pathlib.Path
    emulator: pathlib.Path
    robot: pathlib.Path
    rate: float = 100.0
    lockstep: float = 0.01
    timestep: float = 0.002
    settle: float = 0.5  # s of simulated time per settling round
    contacts: str = "auto"  # "auto": use the foot-sensor board if this build has it; "on"; "off"
    opencr: bool = True  # the OP3's OpenCR on the bus (servos unpowered until the controller powers them)
    timeout: float = 120.0  # wall-clock s


@dataclasses.dataclass
class RunResult:
    """Paths and facts of a finished run."""

    out: pathlib.Path
    truth: list[dict]
    telemetry: list[dict]
    summary: dict
    measured_contacts_board: bool
    fall: FallDetector
    aplomb_returncode: int
    plant_requests: int
    zero_requests: int
    settle_error: float
    sole_pose0: list
    sole_names: list
    attempts: int = 1


def _supports_contact_sensors(aplomb: pathlib.Path, emulator: pathlib.Path, variant: pathlib.Path) -> bool:
    check = subprocess.run([str(aplomb), "check", str(variant)], capture_output=True, text=True)
    if check.returncode != 0:
        return False
    probe = subprocess.run(
        [str(emulator), "--contact-sensor", str(SENSOR_ID), "--help"], capture_output=True, text=True
    )
    return "contact-sensor" in probe.stderr + probe.stdout and "unknown option" not in probe.stderr


def _pump(stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line)
    lines.put("")


def run(config: RunConfig, attempts: int = 3) -> RunResult:
    """Runs the scenario; retries (fresh emulator and plant) when the controller gave up at
    start-up because a servo missed its 5 ms reply timeout on this loaded machine (the error
    `servo N did not answer` before any tick), at most `attempts` times."""
    for attempt in range(1, attempts + 1):
        result = _run_once(config)
        log = (config.out / "aplomb.log").read_text()
        if result.telemetry or "did not answer" not in log or attempt == attempts:
            result.attempts = attempt
            return result
    raise AssertionError("unreachable")


def _run_once(config: RunConfig) -> RunResult:
    out = config.out
    if (out / "aplomb").exists():
        shutil.rmtree(out / "aplomb")
    out.mkdir(parents=True, exist_ok=True)
    robot = RobotFile.read(config.robot)
    variant = out / "robot.yaml"
    sensor_id = OPENCR_SENSOR_ID if config.opencr else SENSOR_ID
    with_sensor = config.contacts == "on"
    if config.contacts == "auto":
        variant.write_text(robot.one_bus_variant(True, sensor_id))
        with_sensor = _supports_contact_sensors(config.aplomb, config.emulator, variant)
    variant.write_text(robot.one_bus_variant(with_sensor, sensor_id))
    xml = out / "robot.xml"
    subprocess.run(
        [str(config.aplomb), "export", str(variant), "-o", str(xml), "--floating-base", "--scene"],
        check=True,
        capture_output=True,
    )
    plant = MujocoPlant(xml, robot.servos, robot.soles, robot.trunk, timestep=config.timestep)
    settle_error = plant.settle(config.settle)
    settled_time = plant.data.time
    fall = FallDetector()

    emulator_cmd = [str(config.emulator), "--bus", ",".join(str(s.id) for s in robot.servos)]
    # timed: a controller cycle that came late steps the plant for the time it took
    emulator_cmd += ["--lockstep", str(config.lockstep), "--lockstep-clock", "timed"]
    if with_sensor:
        emulator_cmd += ["--contact-sensor", str(sensor_id)]
    if config.opencr:
        emulator_cmd += ["--opencr", str(OPENCR_ID)]
    emulator_log = open(out / "emulator.log", "w")
    emulator = subprocess.Popen(
        emulator_cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=emulator_log, text=True, bufsize=1
    )
    aplomb = None
    aplomb_log = open(out / "aplomb.log", "w")
    truth_file = open(out / "truth.jsonl", "w")
    truth = []
    requests = zero_requests = 0
    try:
        first = json.loads(emulator.stdout.readline())
        port = first["ports"][0]
        aplomb = subprocess.Popen(
            [
                str(config.aplomb), "run", str(variant), "--backend", "dynamixel",
                "--port", f"{BUS}={port}", "--rate", str(config.rate),
                "--scenario", str(config.scenario), "--report", str(out / "aplomb"),
            ],
            stdout=aplomb_log,
            stderr=subprocess.STDOUT,
        )
        started = time.monotonic()
        # a reader thread: select() on the pipe would miss lines already in Python's buffer
        lines: queue.Queue = queue.Queue()
        reader = threading.Thread(target=_pump, args=(emulator.stdout, lines), daemon=True)
        reader.start()
        idle_since = None
        while True:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                if aplomb.poll() is not None:
                    idle_since = idle_since or time.monotonic()
                    if time.monotonic() - idle_since > 0.5:
                        break
                if time.monotonic() - started > config.timeout:
                    raise TimeoutError(f"{config.scenario}: no end after {config.timeout} s of wall-clock time")
                continue
            if not line:
                break
            request = json.loads(line)
            dt = float(request["dt"])
            if dt > 0.0:
                plant.step(dt, request["inputs"])
            else:
                zero_requests += 1
            requests += 1
            reply = {"outputs": plant.outputs(), "contacts": plant.contacts_reply(), "imu": plant.imu()}
            emulator.stdin.write(json.dumps(reply) + "\n")
            emulator.stdin.flush()
            if dt > 0.0 or not truth:
                state = plant.truth()
                state["time"] -= settled_time
                state["fallen"] = fall.update(state["time"], state["tilt"], state["height"])
                truth.append(state)
                truth_file.write(json.dumps(state) + "\n")
    finally:
        truth_file.close()
        if aplomb is not None and aplomb.poll() is None:
            aplomb.terminate()
            try:
                aplomb.wait(10)
            except subprocess.TimeoutExpired:
                aplomb.kill()
        emulator.kill()
        emulator.wait()
        emulator_log.close()
        aplomb_log.close()
    telemetry_path = out / "aplomb" / "telemetry.jsonl"
    telemetry = []
    if telemetry_path.exists():
        telemetry = [json.loads(line) for line in telemetry_path.read_text().splitlines()]
    summary_path = out / "aplomb" / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return RunResult(
        out=out,
        truth=truth,
        telemetry=telemetry,
        summary=summary,
        measured_contacts_board=with_sensor,
        fall=fall,
        aplomb_returncode=aplomb.returncode if aplomb is not None else -1,
        plant_requests=requests,
        zero_requests=zero_requests,
        settle_error=settle_error,
        sole_pose0=plant.sole_pose0,
        sole_names=plant.sole_names,
    )


def default_paths() -> dict:
    """Repository paths: the hil-sim folder, the repo, the default robot."""
    hil_sim = pathlib.Path(__file__).resolve().parent.parent
    repo = hil_sim.parent
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", repo / "target"))
    return {
        "hil_sim": hil_sim,
        "repo": repo,
        "robot": repo / "configs" / "op3.yaml",
        "aplomb": target / "debug" / "aplomb",
        "emulator": target / "debug" / "aplomb-dxl-emulator",
        "scenarios": hil_sim / "scenarios",
    }
