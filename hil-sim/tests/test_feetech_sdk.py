"""The vendor's Feetech SDK (PyPI `feetech-servo-sdk`, module `scservo_sdk`) as an independent
client of the STS servo emulator (`aplomb-sts-emulator`, crates/hal-feetech, feature `emulator`).

Nobody here wrote the SDK, so every instruction it gets right against the emulator is one the
emulator speaks as the servos' own client SDK expects: ping, read, write, reg write / action,
sync write and sync read, status error bits, little-endian words.
"""

import json
import subprocess

import pytest
from conftest import REPO, target_dir

scs = pytest.importorskip("scservo_sdk")

IDS = [1, 2, 3, 4, 5, 6]
STS3215 = 777
# STS memory table addresses (LeRobot lerobot/motors/feetech/tables.py)
ADDR_MODEL_NUMBER = 3
ADDR_RETURN_DELAY = 7
ADDR_TORQUE_ENABLE = 40
ADDR_GOAL_POSITION = 42
ADDR_LOCK = 55
ADDR_PRESENT_POSITION = 56
ADDR_STATUS = 65
OVERLOAD = 32  # ERRBIT_OVERLOAD, scservo_sdk/protocol_packet_handler.py


def emulator_binary():
    """Builds the emulator binary (it needs the crate's `emulator` feature) and returns its path."""
    subprocess.run(
        ["cargo", "build", "--quiet", "-p", "aplomb-hal-feetech", "--features", "emulator",
         "--bin", "aplomb-sts-emulator"],
        cwd=REPO,
        check=True,
    )
    path = target_dir() / "debug" / "aplomb-sts-emulator"
    assert path.exists(), f"cargo built aplomb-sts-emulator but {path} is missing"
    return path


@pytest.fixture(scope="module")
def emulator():
    """An SO-101's six STS3215 (ids 1–6, ideal plant) on one pty; servo 6 reports an overload."""
    process = subprocess.Popen(
        [str(emulator_binary()), "--bus", "1-6", "--model", "STS3215", "--time-constant", "0",
         "--status", f"6={OVERLOAD}"],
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
    """An SDK port handler at 1 Mbps and the STS packet handler (protocol end 0: little-endian)."""
    port = scs.PortHandler(emulator)
    assert port.openPort(), f"SDK cannot open {emulator}"
    assert port.setBaudRate(1_000_000)
    yield port, scs.PacketHandler(0)
    port.closePort()


def ok(result, error=0):
    assert result == scs.COMM_SUCCESS, f"communication: {result}"
    assert error == 0, f"status error {error:#04x}"


def test_ping_answers_with_the_model_and_an_absent_id_times_out(link):
    port, packet = link
    for servo_id in IDS[:5]:
        model, result, error = packet.ping(port, servo_id)
        ok(result, error)
        assert model == STS3215
    _, result, _ = packet.ping(port, 9)
    assert result == scs.COMM_RX_TIMEOUT


def test_a_fault_rides_on_the_status_and_the_status_register(link):
    port, packet = link
    model, result, error = packet.ping(port, 6)
    assert result == scs.COMM_SUCCESS and model == STS3215
    assert error == OVERLOAD
    assert packet.getRxPacketError(error) == "[RxPacketError] Overload error!"
    status, result, error = packet.read1ByteTxRx(port, 6, ADDR_STATUS)
    assert result == scs.COMM_SUCCESS
    assert status == OVERLOAD and error == OVERLOAD


def test_read_and_write_one_servo(link):
    port, packet = link
    value, result, error = packet.read2ByteTxRx(port, 2, ADDR_MODEL_NUMBER)
    ok(result, error)
    assert value == STS3215
    ok(*packet.write2ByteTxRx(port, 2, ADDR_GOAL_POSITION, 3000))
    value, result, error = packet.read2ByteTxRx(port, 2, ADDR_GOAL_POSITION)
    ok(result, error)
    assert value == 3000
    # Lock is 1 at power-on; an EEPROM write under Lock 0 reads back, then Lock 1 again.
    lock, result, error = packet.read1ByteTxRx(port, 2, ADDR_LOCK)
    ok(result, error)
    assert lock == 1
    ok(*packet.write1ByteTxRx(port, 2, ADDR_LOCK, 0))
    ok(*packet.write1ByteTxRx(port, 2, ADDR_RETURN_DELAY, 0))
    ok(*packet.write1ByteTxRx(port, 2, ADDR_LOCK, 1))
    delay, result, error = packet.read1ByteTxRx(port, 2, ADDR_RETURN_DELAY)
    ok(result, error)
    assert delay == 0


def test_reg_write_takes_effect_on_action(link):
    port, packet = link
    ok(*packet.regWriteTxRx(port, 3, ADDR_GOAL_POSITION, 2, [0xD0, 0x07]))  # 2000, low byte first
    value, result, error = packet.read2ByteTxRx(port, 3, ADDR_GOAL_POSITION)
    ok(result, error)
    assert value != 2000
    ok(packet.action(port, 3))
    value, result, error = packet.read2ByteTxRx(port, 3, ADDR_GOAL_POSITION)
    ok(result, error)
    assert value == 2000


def test_sync_write_then_sync_read(link):
    port, packet = link
    moving = IDS[:5]  # servo 6's overload keeps its torque off (its unloading condition)
    for servo_id in moving:
        ok(*packet.write1ByteTxRx(port, servo_id, ADDR_TORQUE_ENABLE, 1))
    goals = [1000, 1500, 2000, 2500, 3000]
    writer = scs.GroupSyncWrite(port, packet, ADDR_GOAL_POSITION, 2)
    for servo_id, goal in zip(moving, goals):
        assert writer.addParam(servo_id, [scs.SCS_LOBYTE(goal), scs.SCS_HIBYTE(goal)])
    ok(writer.txPacket())
    reader = scs.GroupSyncRead(port, packet, ADDR_PRESENT_POSITION, 2)
    for servo_id in IDS:
        assert reader.addParam(servo_id)
    ok(reader.txRxPacket())
    assert [reader.getData(i, ADDR_PRESENT_POSITION, 2) for i in moving] == goals
    # the overloaded servo answered too, where it is: at its centre
    assert reader.getData(6, ADDR_PRESENT_POSITION, 2) == 2048
    torque, result, error = packet.read1ByteTxRx(port, 6, ADDR_TORQUE_ENABLE)
    assert result == scs.COMM_SUCCESS and torque == 0


def test_aplomb_scan_lists_the_emulated_servos(emulator, aplomb_bin):
    """`aplomb scan --protocol feetech --port PTY` finds what the SDK finds, with model names."""
    result = subprocess.run(
        [str(aplomb_bin), "scan", "--protocol", "feetech", "--port", emulator, "--baud", "1000000"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    lines = [line for line in result.stdout.splitlines() if line.strip().startswith("id ")]
    assert len(lines) == 6, result.stdout
    for servo_id, line in zip(IDS, lines):
        assert f"id {servo_id:3}" in line and "STS3215" in line and "777" in line, line
    assert "1000000 baud: 6 servo(s)" in result.stdout, result.stdout
