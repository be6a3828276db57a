"""FT 300 driver against the pty simulator: frames built here from the protocol facts
(docs/hil.md: start bytes 0x20 0x4E, six little-endian int16, CRC-16/MODBUS low byte first),
with a CRC written here bit by bit from its definition (not the driver's or pymodbus's).

Waits are bounded by multiples of the machine's measured pace (conftest.measure_pace); a stalled
stream is quiet once a marker frame sent after the stall has arrived (the pty keeps the order),
not after a sleep."""

import os
import struct
import time

import pytest
from conftest import pace_for

from wpl_mbd.hil.ft300 import Ft300
from wpl_mbd.hil.ft300_protocol import FrameParser
from wpl_mbd.hil.ft300_sim import Ft300Simulator

PERIOD_S = 0.01  # the stream's 100 Hz


def crc16_modbus_bitwise(data: bytes) -> int:
    """CRC-16/MODBUS by its definition: reflected polynomial 0xA001, initial value 0xFFFF."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def frame(counts, corrupt=False) -> bytes:
    body = bytes([0x20, 0x4E]) + struct.pack("<6h", *counts)
    crc = crc16_modbus_bitwise(body) ^ (0x0101 if corrupt else 0)
    return body + bytes([crc & 0xFF, crc >> 8])


def wait_for(cond, paces=6.0):
    """Poll ``cond`` for up to ``paces`` x the machine's pace (about 3 s when idle)."""
    end = time.monotonic() + paces * pace_for(__name__)
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.002)
    return False


MARKER = (4321, -4321, 1234, 0, 0, 0)  # counts the stream never carries in these tests (0.01 N each)


def stall_and_quiet(sim, drv) -> None:
    """Stall the stream, then wait until the driver has parsed everything the simulator wrote:
    a marker frame written after the stall is the last thing on the wire."""
    sim.stall(30.0)
    sim.send_raw(frame(MARKER))
    force = tuple(c / 100 for c in MARKER[:3])
    assert wait_for(lambda: drv.latest() is not None and drv.latest().force_N == pytest.approx(force, abs=1e-12))


@pytest.fixture(scope="module")
def _opened():
    sim = Ft300Simulator(seed=3)
    sim.start()
    drv = Ft300(sim.path).open()
    assert drv.wait_frame() is not None
    yield sim, drv
    drv.close()
    sim.stop()


@pytest.fixture
def link(_opened):
    """One opened link for the module (opening costs the 0.5 s stop run); switches reset."""
    sim, drv = _opened
    sim.stall(0.0)
    sim.split_writes(0)
    sim.merge_writes(1)
    sim.set_force((0.0, 0.0, 0.0))
    drv.untare()
    assert wait_for(lambda: drv.connected and drv.age_s() < 0.1)
    return sim, drv


def test_crc_definition_check_value():
    # the CRC catalogue's check value of CRC-16/MODBUS for "123456789" is 0x4B37
    assert crc16_modbus_bitwise(b"123456789") == 0x4B37


def test_identification_and_streamed_force(link):
    sim, drv = link
    assert drv.identification == {"firmware": "1.0.0", "serial_number": 0x12345, "production_year": 2026}
    sim.set_force((3.21, -0.07, 12.5), (0.123, 0.0, -0.004))
    assert wait_for(lambda: drv.latest().force_N[0] != 0.0)
    s = drv.latest()
    assert s.force_N == pytest.approx((321 / 100, -7 / 100, 1250 / 100), abs=1e-12)
    assert s.moment_N_m == pytest.approx((123 / 1000, 0.0, -4 / 1000), abs=1e-12)


def test_frames_from_protocol_facts_parsed_exactly(link):
    sim, drv = link
    stall_and_quiet(sim, drv)
    counts = (12345, -6789, 30000, -1, 32767, -32768)
    before = drv.parser.good_frames
    sim.send_raw(frame(counts))
    assert wait_for(lambda: drv.parser.good_frames == before + 1)
    s = drv.latest()
    assert s.force_N == pytest.approx((123.45, -67.89, 300.0), abs=1e-12)
    assert s.moment_N_m == pytest.approx((-0.001, 32.767, -32.768), abs=1e-12)


def test_bad_crc_dropped_and_counted(link):
    sim, drv = link
    stall_and_quiet(sim, drv)
    good0, bad0 = drv.parser.good_frames, drv.parser.bad_crc_frames
    sim.send_raw(
        frame((100, 0, 0, 0, 0, 0)) + frame((999, 999, 999, 0, 0, 0), corrupt=True) + frame((200, 0, 0, 0, 0, 0))
    )
    assert wait_for(lambda: drv.parser.good_frames == good0 + 2)
    assert drv.parser.bad_crc_frames == bad0 + 1
    assert drv.latest().force_N[0] == pytest.approx(2.0, abs=1e-12)  # never 9.99


def test_bad_crc_from_stream_counted(link):
    sim, drv = link
    bad0 = drv.parser.bad_crc_frames
    sim.inject_bad_crc(3)
    assert wait_for(lambda: drv.parser.bad_crc_frames == bad0 + 3)


def test_resync_after_garbage(link):
    sim, drv = link
    stall_and_quiet(sim, drv)
    good0 = drv.parser.good_frames
    garbage = bytes([0x13, 0x20, 0x4E, 0x00, 0x20, 0x20, 0x4E, 0xFF, 0x20])  # start pairs in the garbage
    sim.send_raw(garbage + frame((-250, 50, 75, 1, 2, 3)))
    assert wait_for(lambda: drv.parser.good_frames == good0 + 1)
    assert drv.latest().force_N == pytest.approx((-2.5, 0.5, 0.75), abs=1e-12)


def test_resync_on_start_pair_inside_data(link):
    sim, drv = link
    stall_and_quiet(sim, drv)
    good0, bad0 = drv.parser.good_frames, drv.parser.bad_crc_frames
    inner = frame((0x4E20, 0x4E20, 5, 0, 0, 0))  # Fx = 20000 is the bytes 0x20 0x4E on the wire
    assert inner[2:4] == bytes([0x20, 0x4E])
    # the reader joins mid-frame: the first start pair it sees is inside the data
    sim.send_raw(inner[2:] + frame((0x4E20, 0x4E20, 7, 0, 0, 0)))
    assert wait_for(lambda: drv.parser.good_frames == good0 + 1)
    assert drv.latest().force_N == pytest.approx((200.0, 200.0, 0.07), abs=1e-12)
    assert drv.parser.bad_crc_frames == bad0  # a start pair in data is not a bad frame


def test_split_and_merged_writes_parse(link):
    sim, drv = link
    bad0 = drv.parser.bad_crc_frames
    sim.split_writes(4)
    n0 = drv.parser.good_frames
    assert wait_for(lambda: drv.parser.good_frames >= n0 + 10)
    sim.split_writes(0)
    sim.merge_writes(3)
    n1 = drv.parser.good_frames
    assert wait_for(lambda: drv.parser.good_frames >= n1 + 9)
    assert drv.parser.bad_crc_frames == bad0


def test_stall_detected_within_two_periods(link):
    sim, drv = link
    from wpl_mbd.hil import ft300_component
    from wpl_mbd.hil.safety import SafetyMonitor

    sensor = ft300_component.Ft300Component("sensor", ft300_component.validate_parameters({}, "f", "k"))
    monitor = SafetyMonitor([sensor], [])

    def stale(age_s):  # the real-time master's check on the component's frame_age_s output
        values = {"sensor": {"frame_age_s": age_s, **{f"measured_force_{a}_N": 0.0 for a in "xyz"}}}
        return any("sensor frame" in v for v in monitor.violations(values, False))

    stall_and_quiet(sim, drv)
    last = drv.latest()
    time.sleep(0.1)  # a stream that did not stall would bring ~10 frames meanwhile
    assert drv.latest() is last  # nothing arrived during the stall
    limit = 2 * PERIOD_S
    assert not stale(0.99 * limit) and stale(1.01 * limit)
    assert stale(time.monotonic() - last.arrival_s)  # this stall, 0.1 s in


def test_clean_stop_returns_sensor_to_modbus():
    sim = Ft300Simulator(seed=1)
    sim.start()
    drv = Ft300(sim.path).open()
    drv.wait_frame()
    assert sim.streaming
    drv.close()
    assert not sim.streaming and sim.stop_runs == 1
    assert drv.last_error is None  # the Modbus read after the 0xFF run was answered
    sent = sim.frames_sent
    time.sleep(0.05)
    assert sim.frames_sent == sent
    sim.stop()


def test_reconnect_after_unplug(link):
    sim, drv = link
    n = drv.reconnects
    sim.unplug()
    assert wait_for(lambda: not drv.connected)
    sim.replug()
    assert wait_for(lambda: drv.reconnects == n + 1 and drv.connected, paces=10.0)
    t_back = time.monotonic()
    sim.set_force((1.0, 2.0, 3.0))
    assert wait_for(lambda: drv.latest().arrival_s > t_back and drv.latest().force_N[2] == pytest.approx(3.0))
    assert drv.disconnects >= 1


def test_parser_counts_without_a_port():
    p = FrameParser()
    stream = frame((1, 2, 3, 4, 5, 6)) + frame((7, 8, 9, 0, 0, 0), corrupt=True) + frame((7, 8, 9, 0, 0, 0))
    out = []
    for i in range(0, len(stream), 5):  # split reads
        out += p.feed(stream[i : i + 5])
    assert [f.counts for f in out] == [(1, 2, 3, 4, 5, 6), (7, 8, 9, 0, 0, 0)]
    assert p.bad_crc_frames == 1 and p.good_frames == 2


def test_tare_zeroes_the_handle(link):
    sim, drv = link
    sim.set_force((5.0, -1.0, 0.5))
    assert wait_for(lambda: drv.latest().force_N[0] == pytest.approx(5.0))
    drv.tare()
    sim.set_force((6.0, -1.0, 0.5))
    assert wait_for(lambda: drv.latest().force_N == pytest.approx((1.0, 0.0, 0.0), abs=1e-12))


def test_the_simulator_process_streams_the_force_the_parent_sets():
    """Dry runs run the simulator in a process of its own; the driver reads the parent's force in
    0.01 N counts (0x4E20 = 20000 counts = 200 N is a start-byte pair inside the data)."""
    from wpl_mbd.hil.ft300_sim_process import Ft300SimulatorProcess

    sim = Ft300SimulatorProcess(seed=3)
    path = sim.start()
    try:
        sim.set_force((200.0, -1.23, 0.5), (0.001, 0.0, -0.002))
        drv = Ft300(path).open()
        try:
            assert wait_for(lambda: drv.latest() is not None and drv.latest().force_N[0] == pytest.approx(200.0))
            frame = drv.latest()
            assert frame.force_N == pytest.approx((200.0, -1.23, 0.5), abs=1e-12)  # 20000, -123, 50 counts
            assert frame.moment_N_m == pytest.approx((0.001, 0.0, -0.002), abs=1e-12)  # 1, 0, -2 counts
            assert drv.parser.bad_crc_frames == 0
        finally:
            drv.close()
    finally:
        sim.stop()
    assert not os.path.lexists(path)


def test_the_lockstep_simulator_process_sends_one_frame_per_request_and_none_of_its_own():
    """Lockstep dry runs: each request_frame is one frame with its force, in order; no stream besides."""
    from wpl_mbd.hil.ft300_sim_process import Ft300SimulatorProcess

    sim = Ft300SimulatorProcess(seed=3, lockstep=True)
    path = sim.start()
    try:
        drv = Ft300(path).open()
        try:
            for k, force in enumerate([(1.0, -2.0, 3.0), (0.25, 0.5, -0.75), (0.0, 0.0, 10.0)], start=1):
                sim.request_frame(force)
                assert wait_for(lambda k=k: drv.parser.good_frames == k)
                assert drv.latest().force_N == pytest.approx(force, abs=1e-12)
            time.sleep(0.1)  # a stream of its own would bring ~10 frames meanwhile
            assert drv.parser.good_frames == 3
        finally:
            drv.close()
    finally:
        sim.stop()
