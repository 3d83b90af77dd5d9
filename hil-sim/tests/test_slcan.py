"""python-can's `slcan` interface (PyPI `python-can`) as an independent client of the CAN
emulator (`aplomb-can-emulator`, crates/hal-can, feature `emulator`).

Nobody here wrote python-can, and the MIT-mode packing below is written from the published
frame layout (servo-buses.md 3.1), not from the Rust codec: what python-can sends and what this
file decodes are checks of the emulator's slcan and firmware side. Every test runs against both
adapter firmwares the emulator has: Lawicel (answers every command with CR or BEL) and the stock
CANable 2.0 firmware (answers none; python-can never waits for an answer, so both must work).
"""

import json
import queue
import subprocess
import threading
import time

import pytest
from conftest import REPO, target_dir

can = pytest.importorskip("can")

ENABLE = bytes([0xFF] * 7 + [0xFC])
DISABLE = bytes([0xFF] * 7 + [0xFD])

# (P, V, T) ranges of the two models, Kp 0–500, Kd 0–5.
DM_J4310 = dict(p=12.5, v=30.0, t=10.0)
AK80_9 = dict(p=12.5, v=50.0, t=18.0)


def float_to_uint(x, lo, hi, bits):
    """The reference clients' truncating encoder, clamped first."""
    x = min(max(x, lo), hi)
    return int((x - lo) * ((1 << bits) - 1) / (hi - lo))


def uint_to_float(u, lo, hi, bits):
    return u * (hi - lo) / ((1 << bits) - 1) + lo


def mit_command(ranges, p, v, kp, kd, t):
    pi = float_to_uint(p, -ranges["p"], ranges["p"], 16)
    vi = float_to_uint(v, -ranges["v"], ranges["v"], 12)
    kpi = float_to_uint(kp, 0.0, 500.0, 12)
    kdi = float_to_uint(kd, 0.0, 5.0, 12)
    ti = float_to_uint(t, -ranges["t"], ranges["t"], 12)
    return bytes(
        [pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (kpi >> 8), kpi & 0xFF, kdi >> 4, ((kdi & 0xF) << 4) | (ti >> 8), ti & 0xFF]
    )


def mit_reply(ranges, data):
    """(byte 0, position rad, velocity rad/s, torque N·m) of a reply."""
    p = data[1] << 8 | data[2]
    v = data[3] << 4 | data[4] >> 4
    t = (data[4] & 0xF) << 8 | data[5]
    return (
        data[0],
        uint_to_float(p, -ranges["p"], ranges["p"], 16),
        uint_to_float(v, -ranges["v"], ranges["v"], 12),
        uint_to_float(t, -ranges["t"], ranges["t"], 12),
    )


def emulator_bin():
    """Builds the emulator (behind hal-can's `emulator` feature) and returns its path."""
    subprocess.run(
        ["cargo", "build", "--quiet", "-p", "aplomb-hal-can", "--features", "emulator", "--bin", "aplomb-can-emulator"],
        cwd=REPO,
        check=True,
    )
    path = target_dir() / "debug" / "aplomb-can-emulator"
    assert path.exists(), f"cargo built the emulator but {path} is missing"
    return path


class Emulator:
    """The emulator process with its stdout read into a queue of JSON objects."""

    def __init__(self, *motors, adapter="lawicel"):
        args = [str(emulator_bin()), "--adapter", adapter]
        for motor in motors:
            args += ["--motor", motor]
        self.process = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.header = json.loads(self.process.stdout.readline())
        self.lines = queue.Queue()
        self.commands = []  # slcan commands the adapter received, in order
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.process.stdout:
            obj = json.loads(line)
            if "slcan" in obj:
                self.commands.append(obj["slcan"])
            else:
                self.lines.put(obj)

    def ask(self, request, key, timeout=5.0):
        """Writes a JSON request to stdin; returns the first answer carrying `key`."""
        self.process.stdin.write(json.dumps(request) + "\n")
        self.process.stdin.flush()
        return self.wait_for(key, timeout)

    def wait_for(self, key, timeout=5.0):
        deadline = time.monotonic() + timeout
        seen = []
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.05)
            except queue.Empty:
                continue
            if key in line:
                return line, seen
            seen.append(line)
        raise AssertionError(f"no {key!r} line from the emulator; saw {seen}")

    def close(self):
        self.process.stdin.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


@pytest.fixture(params=["lawicel", "canable-stock"])
def emulator(request):
    emu = Emulator("1:dm-j4310", "2:ak80-9", adapter=request.param)
    yield emu
    emu.close()


def open_bus(emulator):
    # servo-buses.md 3.4: python-can needs sleep_after_open=0 on a pty.
    return can.Bus(interface="slcan", channel=emulator.header["pty"], bitrate=1_000_000, sleep_after_open=0)


def exchange(bus, arbitration_id, data, timeout=1.0):
    bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
    reply = bus.recv(timeout=timeout)
    assert reply is not None, f"no reply to frame {arbitration_id:#x} {data.hex()}"
    return reply


def test_header_names_the_pty_and_the_motors(emulator):
    header = emulator.header
    assert header["pty"].startswith("/dev/")
    assert header["bitrate"] == 1_000_000
    # The stock CANable 2.0's S7 is 750 kbit/s (canable2-fw inc/can.h), Lawicel's 800 kbit/s.
    assert header["s7_bitrate"] == {"lawicel": 800_000, "canable-stock": 750_000}[header["adapter"]]
    assert [(m["id"], m["model"], m["reply_id"], m["reply_format"]) for m in header["motors"]] == [
        (1, "dm-j4310", 0x11, "damiao"),
        (2, "ak80-9", 0, "cube-mars"),
    ]


def test_python_can_opens_enables_commands_and_decodes_a_damiao_motor(emulator):
    bus = open_bus(emulator)
    try:
        reply = exchange(bus, 0x001, ENABLE)
        assert reply.arbitration_id == 0x11 and reply.dlc == 8
        assert reply.data[0] == (1 << 4) | 1, "state nibble 1 (enabled), id nibble 1"

        # MIT q = 1.0 rad, kp = 5, kd = 1 for 1.2 s: the plant (J 0.01, b 0.05) is overdamped
        # with a 0.2 s time constant, so it ends within a few % of 1 rad, never past it.
        frame = mit_command(DM_J4310, 1.0, 0.0, 5.0, 1.0, 0.0)
        positions = []
        start = time.monotonic()
        while time.monotonic() - start < 1.2:
            reply = exchange(bus, 0x001, frame)
            assert reply.arbitration_id == 0x11
            head, p, v, t = mit_reply(DM_J4310, reply.data)
            assert head >> 4 == 1 and head & 0xF == 1
            assert 0 <= reply.data[6] < 100 and 0 <= reply.data[7] < 100, "temperatures in °C"
            positions.append(p)
            time.sleep(0.005)
        assert positions[0] < 0.2
        assert 0.9 < positions[-1] <= 1.0 + 1e-3, positions[-10:]
        quantum = 25.0 / 65535
        assert all(b >= a - 2 * quantum for a, b in zip(positions, positions[1:])), "overdamped: no reversal"

        reply = exchange(bus, 0x001, DISABLE)
        assert reply.data[0] >> 4 == 0, "state nibble 0 (disabled)"
    finally:
        bus.shutdown()

    # The plant is where the last reply said (within a quantum, plus what it moved since).
    state, _ = emulator.ask({"state": 1}, "state")
    assert abs(state["state"]["position"] - positions[-1]) < 0.01
    assert state["state"]["enabled"] is False

    # python-can's set-up as the adapter saw it (servo-buses.md 3.4): C, S8, "", O.
    commands = list(emulator.commands)
    assert commands[:4] == ["C", "S8", "", "O"], commands


def test_only_an_acknowledging_adapter_answers_set_up_commands(emulator):
    """The stock firmware answers `V` and nothing else; Lawicel answers CR (or BEL)."""
    import serial  # pyserial, python-can's own dependency for slcan

    port = serial.Serial(emulator.header["pty"], timeout=0.3)
    try:
        port.write(b"C\r")
        ack = port.read(1)
        port.write(b"V\r")
        version = port.read_until(b"\r")
    finally:
        port.close()
    if emulator.header["adapter"] == "lawicel":
        assert ack in (b"\r", b"\x07"), ack
        assert version == b"V1013\r", version
    else:
        assert ack == b"", f"the stock CANable firmware acknowledged: {ack!r}"
        assert b"canable2-fw" in version, version


def test_python_can_sees_injected_cubemars_faults_and_dropped_replies(emulator):
    bus = open_bus(emulator)
    try:
        reply = exchange(bus, 0x002, ENABLE)
        assert reply.arbitration_id == 0 and reply.dlc == 8 and reply.data[0] == 2
        assert reply.data[7] == 0, "no error"

        answer, _ = emulator.ask({"fault": {"id": 2, "error": 1, "temperature": 91.0}}, "fault")
        assert answer == {"fault": 2, "ok": True}
        reply = exchange(bus, 0x002, mit_command(AK80_9, 0.5, 0.0, 10.0, 0.5, 0.0))
        assert (reply.data[6], reply.data[7]) == (91, 1), "temperature 91 °C, error 1 (over-temperature)"

        emulator.ask({"fault": {"id": 2, "drop_replies": 2}}, "fault")
        for _ in range(2):
            bus.send(can.Message(arbitration_id=0x002, data=mit_command(AK80_9, 0.0, 0.0, 0.0, 0.0, 0.0), is_extended_id=False))
            assert bus.recv(timeout=0.2) is None, "the reply should have been dropped"
        reply = exchange(bus, 0x002, mit_command(AK80_9, 0.0, 0.0, 0.0, 0.0, 0.0))
        assert reply.data[0] == 2
        # Motor 1 (Damiao) was never enabled: it answers its refresh request with state 0.
        reply = exchange(bus, 0x7FF, bytes([0x01, 0x00, 0xCC, 0, 0, 0, 0, 0]))
        assert reply.arbitration_id == 0x11 and reply.data[0] == 0x01
    finally:
        bus.shutdown()
