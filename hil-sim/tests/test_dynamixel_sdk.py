"""The official ROBOTIS DynamixelSDK (PyPI `dynamixel-sdk`) as an independent client of the
Dynamixel emulator (`aplomb-dxl-emulator`, crates/hal-dynamixel).

Nobody here wrote the SDK, so every instruction it gets right against the emulator is one the
emulator speaks as the servos' own client SDK expects.
"""

import json
import subprocess

import pytest
from conftest import cargo_bin

sdk = pytest.importorskip("dynamixel_sdk")

IDS = [1, 2, 3]
XM430_W350 = 1020
ADDR_TORQUE_ENABLE = 64
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_POSITION = 132
ADDR_HARDWARE_ERROR = 70


@pytest.fixture(scope="module")
def emulator():
    """The emulator binary serving servos 1–3 (XM430-W350, ideal plant) on one pty."""
    binary = cargo_bin("aplomb-dxl-emulator", "aplomb-hal-dynamixel", ("emulator",))
    process = subprocess.Popen(
        [str(binary), "--bus", "1-3", "--model", "XM430-W350", "--time-constant", "0"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    first = json.loads(process.stdout.readline())
    assert first["ids"] == [IDS]
    yield first["ports"][0]
    process.stdin.close()
    try:
        process.wait(timeout=5)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


@pytest.fixture()
def link(emulator):
    """An SDK port handler (1 Mbps) and a Protocol 2.0 packet handler."""
    port = sdk.PortHandler(emulator)
    assert port.openPort(), f"SDK cannot open {emulator}"
    assert port.setBaudRate(1_000_000)
    yield port, sdk.PacketHandler(2.0)
    port.closePort()


def ok(result, error=0):
    assert result == sdk.COMM_SUCCESS, f"communication: {result}"
    assert error == 0, f"status error {error:#04x}"


def test_ping_answers_with_the_model_and_an_absent_id_times_out(link):
    port, packet = link
    for dxl_id in IDS:
        model, result, error = packet.ping(port, dxl_id)
        ok(result, error)
        assert model == XM430_W350
    _, result, _ = packet.ping(port, 9)
    assert result == sdk.COMM_RX_TIMEOUT


def test_broadcast_ping_finds_every_servo(link):
    port, packet = link
    found, result = packet.broadcastPing(port)
    ok(result)
    assert sorted(found) == IDS
    assert all(found[i][0] == XM430_W350 for i in IDS)


def test_read_and_write_one_servo(link):
    port, packet = link
    ok(*packet.write4ByteTxRx(port, 2, ADDR_GOAL_POSITION, 3000))
    value, result, error = packet.read4ByteTxRx(port, 2, ADDR_GOAL_POSITION)
    ok(result, error)
    assert value == 3000
    # Read-only register: the emulator answers with an Access Error (7), as a servo does.
    _, error = packet.write1ByteTxRx(port, 2, ADDR_HARDWARE_ERROR, 1)
    assert error & 0x7F == 7


def test_a_value_holding_the_header_bytes_goes_through_both_ways(link):
    # 0x00FDFFFF is FF FF FD 00 on the wire: the SDK sends it unstuffed (servo-buses.md 2.2),
    # the emulator sends it back stuffed.
    port, packet = link
    ok(*packet.write4ByteTxRx(port, 1, ADDR_PROFILE_VELOCITY, 0x00FDFFFF))
    value, result, error = packet.read4ByteTxRx(port, 1, ADDR_PROFILE_VELOCITY)
    ok(result, error)
    assert value == 0x00FDFFFF
    ok(*packet.write4ByteTxRx(port, 1, ADDR_PROFILE_VELOCITY, 0))


def sync_write_goals(port, packet, goals):
    for dxl_id in IDS:
        ok(*packet.write1ByteTxRx(port, dxl_id, ADDR_TORQUE_ENABLE, 1))
    writer = sdk.GroupSyncWrite(port, packet, ADDR_GOAL_POSITION, 4)
    for dxl_id, goal in zip(IDS, goals):
        assert writer.addParam(dxl_id, list(goal.to_bytes(4, "little")))
    ok(writer.txPacket())


def test_sync_write_then_sync_read(link):
    port, packet = link
    goals = [1000, 2000, 3000]
    sync_write_goals(port, packet, goals)
    reader = sdk.GroupSyncRead(port, packet, ADDR_PRESENT_POSITION, 4)
    for dxl_id in IDS:
        assert reader.addParam(dxl_id)
    ok(reader.txRxPacket())
    assert [reader.getData(i, ADDR_PRESENT_POSITION, 4) for i in IDS] == goals


def test_sync_write_then_fast_sync_read(link):
    port, packet = link
    goals = [1500, 2500, 3500]
    sync_write_goals(port, packet, goals)
    reader = sdk.GroupSyncRead(port, packet, ADDR_PRESENT_POSITION, 4)
    for dxl_id in IDS:
        assert reader.addParam(dxl_id)
    ok(reader.fastSyncRead())
    assert [reader.getData(i, ADDR_PRESENT_POSITION, 4) for i in IDS] == goals


def test_bulk_read_of_different_blocks(link):
    port, packet = link
    ok(*packet.write4ByteTxRx(port, 3, ADDR_GOAL_POSITION, 2222))
    reader = sdk.GroupBulkRead(port, packet)
    assert reader.addParam(1, ADDR_TORQUE_ENABLE, 1)
    assert reader.addParam(3, ADDR_GOAL_POSITION, 4)
    ok(reader.txRxPacket())
    assert reader.getData(3, ADDR_GOAL_POSITION, 4) == 2222
    assert reader.getData(1, ADDR_TORQUE_ENABLE, 1) in (0, 1)


def test_aplomb_scan_lists_the_emulated_servos(emulator, aplomb_bin):
    """`aplomb scan --port PTY` finds what the SDK finds (broadcast ping, model names)."""
    result = subprocess.run(
        [str(aplomb_bin), "scan", "--port", emulator, "--baud", "1000000"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    lines = [line.split() for line in result.stdout.splitlines() if line.strip().startswith("id ")]
    assert [int(line[1]) for line in lines] == IDS, result.stdout
    assert all("XM430-W350" in line for line in lines), result.stdout


def test_lockstep_mode_hands_the_plant_to_the_parent_process():
    """With --lockstep the emulator asks its parent for every plant step (JSON lines): the
    parent sees the goals the SDK wrote and decides the positions the SDK reads back."""
    import math

    binary = cargo_bin("aplomb-dxl-emulator", "aplomb-hal-dynamixel", ("emulator",))
    process = subprocess.Popen(
        [str(binary), "--bus", "1,2", "--lockstep", "0.01"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        port_path = json.loads(process.stdout.readline())["ports"][0]
        rad_per_pulse = 2 * math.pi / 4096
        # first the plant's initial state (dt = 0, nothing moves): both servos at pulse 2048;
        # until it is answered the emulator serves nothing
        initial = json.loads(process.stdout.readline())
        assert initial["dt"] == 0.0 and len(initial["inputs"]) == 2
        at_rest = {"position": 2048 * rad_per_pulse, "velocity": 0.0, "torque": 0.0, "voltage": 12.0,
                   "temperature": 35.0}
        process.stdin.write(json.dumps({"outputs": [at_rest, at_rest]}) + "\n")
        process.stdin.flush()
        port = sdk.PortHandler(port_path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        packet = sdk.PacketHandler(2.0)
        for dxl_id in (1, 2):
            ok(*packet.write1ByteTxRx(port, dxl_id, ADDR_TORQUE_ENABLE, 1))
        writer = sdk.GroupSyncWrite(port, packet, ADDR_GOAL_POSITION, 4)
        writer.addParam(1, list((1024).to_bytes(4, "little")))
        writer.addParam(2, list((3072).to_bytes(4, "little")))
        ok(writer.txPacket())
        request = json.loads(process.stdout.readline())
        assert request["dt"] == 0.01
        goals = [i["goal_position"] / rad_per_pulse for i in request["inputs"]]
        assert [round(g) for g in goals] == [1024, 3072]
        assert all(i["torque_enabled"] for i in request["inputs"])
        # The parent's plant: halfway from the start (pulse 2048) to each goal.
        outputs = [
            {"position": (2048 + g) / 2 * rad_per_pulse, "velocity": 0.0, "torque": 0.0, "voltage": 12.0,
             "temperature": 40.0}
            for g in goals
        ]
        process.stdin.write(json.dumps({"outputs": outputs}) + "\n")
        process.stdin.flush()
        for dxl_id, expected in ((1, 1536), (2, 2560)):
            value, result, error = packet.read4ByteTxRx(port, dxl_id, ADDR_PRESENT_POSITION)
            ok(result, error)
            assert value == expected
        temperature, result, error = packet.read1ByteTxRx(port, 1, 146)
        ok(result, error)
        assert temperature == 40
        port.closePort()
    finally:
        process.kill()
        process.wait()


class Emulator:
    """The emulator binary with extra flags, its first line read; closes it on exit.

    The SDK waits 2 × LATENCY_TIMER + 2 ms for a reply (its `port_handler.setPacketTimeout`,
    16 ms by default for an FTDI adapter); on a loaded test machine the emulator's thread can
    be late by more, so these tests allow 100 ms, and restore the SDK's value after."""

    def __init__(self, *flags: str):
        binary = cargo_bin("aplomb-dxl-emulator", "aplomb-hal-dynamixel", ("emulator",))
        self.process = subprocess.Popen(
            [str(binary), "--time-constant", "0", *flags], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.first = json.loads(self.process.stdout.readline())

    def __enter__(self):
        from dynamixel_sdk import port_handler

        self.latency_timer = port_handler.LATENCY_TIMER
        port_handler.LATENCY_TIMER = 100
        port = sdk.PortHandler(self.first["ports"][0])
        assert port.openPort() and port.setBaudRate(1_000_000)
        self.port = port
        return port, sdk.PacketHandler(2.0)

    def __exit__(self, *exc):
        from dynamixel_sdk import port_handler

        port_handler.LATENCY_TIMER = self.latency_timer
        self.port.closePort()
        self.process.stdin.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


ADDR_RETURN_DELAY = 9
ADDR_STATUS_RETURN_LEVEL = 68
ADDR_BUS_WATCHDOG = 98
ADDR_INDIRECT_ADDRESS_1 = 168


def test_status_return_level_1_answers_reads_but_not_writes_and_0_only_pings():
    with Emulator("--bus", "1,2") as (port, packet):
        ok(*packet.write1ByteTxRx(port, 1, 65, 1))
        # the write of level 1 already gets no status (the level in force once it is done)
        result, _ = packet.write1ByteTxRx(port, 1, ADDR_STATUS_RETURN_LEVEL, 1)
        assert result == sdk.COMM_RX_TIMEOUT
        value, result, error = packet.read1ByteTxRx(port, 1, ADDR_STATUS_RETURN_LEVEL)
        ok(result, error)
        assert value == 1
        # a write is applied without a status: the SDK times out, the value is there
        result, _ = packet.write1ByteTxRx(port, 1, 65, 0)
        assert result == sdk.COMM_RX_TIMEOUT
        value, result, error = packet.read1ByteTxRx(port, 1, 65)
        ok(result, error)
        assert value == 0
        # level 0: a read times out, a ping still answers
        packet.write1ByteTxRx(port, 1, ADDR_STATUS_RETURN_LEVEL, 0)
        _, result, _ = packet.read1ByteTxRx(port, 1, 65)
        assert result == sdk.COMM_RX_TIMEOUT
        _, result, error = packet.ping(port, 1)
        ok(result, error)
        # servo 2 is untouched: answers everything
        ok(*packet.write1ByteTxRx(port, 2, 65, 1))


def test_fast_sync_read_gets_no_answer_from_firmware_older_than_45():
    with Emulator("--bus", "1-3", "--firmware-of", "2=44") as (port, packet):
        model, result, error = packet.ping(port, 2)
        ok(result, error)
        # Read of Firmware Version (6)
        version, result, error = packet.read1ByteTxRx(port, 2, 6)
        ok(result, error)
        assert version == 44
        reader = sdk.GroupSyncRead(port, packet, ADDR_PRESENT_POSITION, 4)
        for dxl_id in IDS:
            assert reader.addParam(dxl_id)
        assert reader.fastSyncRead() != sdk.COMM_SUCCESS, "servo 2's block never comes"
        ok(reader.txRxPacket())
        # without servo 2 the Fast Sync Read is whole
        fast = sdk.GroupSyncRead(port, packet, ADDR_PRESENT_POSITION, 4)
        assert fast.addParam(1) and fast.addParam(3)
        ok(fast.fastSyncRead())
        assert fast.getData(3, ADDR_PRESENT_POSITION, 4) == 2048


def test_servos_behind_the_opencr_answer_only_once_it_powers_them():
    with Emulator("--bus", "1-3", "--opencr") as (port, packet):
        _, result, _ = packet.ping(port, 1)
        assert result == sdk.COMM_RX_TIMEOUT, "unpowered"
        model, result, error = packet.ping(port, 200)
        ok(result, error)
        assert model == 0x7400
        power, result, error = packet.read1ByteTxRx(port, 200, 24)
        ok(result, error)
        assert power == 0
        # what the ROBOTIS OP3 manager does: write 1 to dynamixel_power
        ok(*packet.write1ByteTxRx(port, 200, 24, 1))
        model, result, error = packet.ping(port, 1)
        ok(result, error)
        assert model == XM430_W350
        # the IMU of an upright trunk at rest: +1 g (16384 counts) on z
        acc_z, result, error = packet.read2ByteTxRx(port, 200, 42)
        ok(result, error)
        assert acc_z == 16384
        found, result = packet.broadcastPing(port)
        ok(result)
        assert sorted(found) == [1, 2, 3, 200]


def test_a_reboot_resets_the_indirect_addresses_and_torque():
    with Emulator("--bus", "1,2") as (port, packet):
        ok(*packet.write2ByteTxRx(port, 1, ADDR_INDIRECT_ADDRESS_1, ADDR_PRESENT_POSITION))
        ok(*packet.write1ByteTxRx(port, 1, ADDR_RETURN_DELAY, 0))
        ok(*packet.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1))
        value, result, error = packet.read2ByteTxRx(port, 1, ADDR_INDIRECT_ADDRESS_1)
        ok(result, error)
        assert value == ADDR_PRESENT_POSITION
        ok(*packet.reboot(port, 1))
        value, result, error = packet.read2ByteTxRx(port, 1, ADDR_INDIRECT_ADDRESS_1)
        ok(result, error)
        assert value == 224, "Indirect Address 1 back to its initial value"
        torque, result, error = packet.read1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE)
        ok(result, error)
        assert torque == 0
        delay, result, error = packet.read1ByteTxRx(port, 1, ADDR_RETURN_DELAY)
        ok(result, error)
        assert delay == 0, "EEPROM kept"


def test_the_bus_watchdog_trips_and_refuses_goals_until_cleared():
    import time

    with Emulator("--bus", "1") as (port, packet):
        ok(*packet.write1ByteTxRx(port, 1, ADDR_TORQUE_ENABLE, 1))
        ok(*packet.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 1))  # 20 ms
        time.sleep(0.1)
        value, result, error = packet.read1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG)
        ok(result, error)
        assert value == 255, "-1: tripped"
        result, error = packet.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 1000)
        assert result == sdk.COMM_SUCCESS and error & 0x7F == 4, "Data Range Error"
        ok(*packet.write1ByteTxRx(port, 1, ADDR_BUS_WATCHDOG, 0))
        ok(*packet.write4ByteTxRx(port, 1, ADDR_GOAL_POSITION, 1000))


def test_a_robot_left_with_torque_on_at_a_posture_and_its_writes_logged(tmp_path):
    log = tmp_path / "writes.jsonl"
    with Emulator("--bus", "1,2", "--torque-on", "--posture", "1500,2600", "--log-writes", str(log)) as (port, packet):
        for dxl_id, pulses in ((1, 1500), (2, 2600)):
            torque, result, error = packet.read1ByteTxRx(port, dxl_id, ADDR_TORQUE_ENABLE)
            ok(result, error)
            assert torque == 1
            position, result, error = packet.read4ByteTxRx(port, dxl_id, ADDR_PRESENT_POSITION)
            ok(result, error)
            assert position == pulses
        ok(*packet.write1ByteTxRx(port, 2, ADDR_TORQUE_ENABLE, 0))
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(e["id"], e["targets"], e["data"], e["error"]) for e in events] == [(2, [ADDR_TORQUE_ENABLE], [0], 0)]
