"""Transports: the in-process link with simulated faults, and the serial one against a device on a pty pair."""

from __future__ import annotations

import math
import os
import select
import threading

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError
from lightscan._core.types import ImageSize
from lightscan.correct import (
    DetectionSettings,
    InProcessTransport,
    LinkFaults,
    SensorBoard,
    SerialTransport,
    detect_boards,
)
from lightscan.correct.protocol import BoardFirmware, GarbledLine, LinkTiming, Reply, Request, decode_line, parse_reply
from lightscan.correct.transport import Transport, corrupt_line
from lightscan.sim import VirtualProjector, default_rig_model
from lightscan.sim.sensor_boards import VirtualSensorBoards, random_board_placements

PROJECTOR = ImageSize(1024, 768)
GRAY_BOUND_PX = 4.0  # 8 bits on 1024 px: 4 px stripes (see test_detect.py)
#: The simulated device drops every DROP_EVERY-th reply line, corrupts every CORRUPT_EVERY-th and
#: holds every LATE_EVERY-th back until the next request has come (it then carries an old sequence number).
DROP_EVERY = 7
CORRUPT_EVERY = 5
LATE_EVERY = 11


def _firmware(values=(1, 2, 3, 4), board_id=1):
    return BoardFirmware(board_id, len(values), lambda: np.array(values))


def test_transports_implement_the_protocol():
    assert isinstance(InProcessTransport([]), Transport)
    with SerialTransport("loop://", reset_wait_s=0) as serial_link:
        assert isinstance(serial_link, Transport)


def test_in_process_faults_lose_garble_and_delay_replies():
    req = Request("CD", None, 1, "2").line()
    lost = InProcessTransport([_firmware()], faults=LinkFaults(drop=1.0))
    lost.send(req)
    assert lost.receive(0.05) is None

    garbled = InProcessTransport([_firmware()], faults=LinkFaults(corrupt=1.0), rng=0)
    for seq in range(50):
        garbled.send(Request("CD", None, seq, "2").line())
        line = garbled.receive(0.05)
        assert line is not None
        with pytest.raises(GarbledLine):
            decode_line(line)

    late = InProcessTransport([_firmware()], faults=LinkFaults(late=1.0))
    late.send(req)
    assert late.receive(0.05) is None
    late.send(Request("CD", None, 2, "3").line())
    assert parse_reply(late.receive(0.05)).seq == 1  # the first reply arrives only after the second request

    dead = InProcessTransport([_firmware(board_id=1), _firmware(board_id=2)], faults=LinkFaults(dead_boards=(2,)))
    dead.send(req)
    assert parse_reply(dead.receive(0.05)).board_id == 1 and dead.receive(0.05) is None


def test_corrupt_line_changes_exactly_one_character():
    rng = np.random.default_rng(0)
    line = Reply(3, 17, (812, 807, 799, 815)).line()
    for _ in range(100):
        bad = corrupt_line(line, rng)
        assert len(bad) == len(line) and bad.endswith("\n")
        assert sum(a != b for a, b in zip(bad, line, strict=True)) == 1


def test_in_process_transport_rejects_bad_input():
    with pytest.raises(InputError, match="distinct"):
        InProcessTransport([_firmware(), _firmware()])
    with pytest.raises(InputError, match="BoardFirmware"):
        InProcessTransport([object()])  # type: ignore[list-item]
    with pytest.raises(InputError, match="drop"):
        LinkFaults(drop=1.5)


def test_serial_transport_reads_lines_and_times_out():
    with SerialTransport("loop://", 115200, reset_wait_s=0) as link:
        link.send("R 1 2 3 *00\n")
        assert link.receive(0.5) == "R 1 2 3 *00"
        assert link.receive(0.05) is None
        link._serial.write(b"R 1 \xff *00\n")  # a byte that is not ASCII comes back replaced: garbled
        got = link.receive(0.5)
        assert got is not None and "\ufffd" in got
        with pytest.raises(GarbledLine):
            decode_line(got)
    with pytest.raises(DeviceError, match="cannot open"):
        SerialTransport("/dev/no-such-port-here", reset_wait_s=0)


class _SerialBoards(threading.Thread):
    """A device on the far end of a pty: the boards' firmware behind a base station, with a faulty radio."""

    def __init__(self, master_fd: int, firmwares: list[BoardFirmware]) -> None:
        super().__init__(daemon=True)
        self.master_fd = master_fd
        self.firmwares = firmwares
        self.stop = threading.Event()
        self.replies = self.dropped = self.corrupted = self.late = 0
        self.held: list[str] = []
        self.rng = np.random.default_rng(0)

    def run(self) -> None:
        buffer = b""
        while not self.stop.is_set():
            ready, _, _ = select.select([self.master_fd], [], [], 0.02)
            if not ready:
                continue
            try:
                buffer += os.read(self.master_fd, 1024)
            except OSError:
                return
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                for old in self.held:
                    os.write(self.master_fd, old.encode("ascii"))
                self.held = []
                for fw in self.firmwares:
                    for reply in fw.handle(line + b"\n"):
                        self.replies += 1
                        if self.replies % DROP_EVERY == 0:
                            self.dropped += 1
                            continue
                        if self.replies % CORRUPT_EVERY == 0:
                            self.corrupted += 1
                            reply = corrupt_line(reply, self.rng)
                        if self.replies % LATE_EVERY == 0:
                            self.late += 1
                            self.held.append(reply)
                            continue
                        os.write(self.master_fd, reply.encode("ascii"))


def test_detection_over_a_serial_port_with_dropped_and_corrupted_lines():
    rig = default_rig_model(projector_size=PROJECTOR)
    boards = [SensorBoard(1, 120.0, 90.0), SensorBoard(2, 80.0, 60.0)]
    placed = random_board_placements(rig, boards, max_tilt_rad=math.radians(45), distance_mm=500.0, rng=8)
    projector = VirtualProjector(rig.projector.size)
    virtual = VirtualSensorBoards(rig, projector, placed, rng=9)
    firmwares = [BoardFirmware(b.board_id, b.n_sensors, lambda b=b: virtual.sample(b.board_id)) for b in boards]
    master, slave = os.openpty()
    device = _SerialBoards(master, firmwares)
    device.start()
    try:
        with SerialTransport(os.ttyname(slave), 115200, reset_wait_s=0.1) as link:
            settings = DetectionSettings(max_retries=4, timing=LinkTiming(reply_timeout_s=0.1))
            result = detect_boards(boards, link, projector, settings=settings)
    finally:
        device.stop.set()
        device.join(2.0)
        os.close(slave)
        os.close(master)
    assert device.dropped > 0 and device.corrupted > 0 and device.late > 0
    assert [b.status for b in result.boards] == ["ok", "ok"], [b.reason for b in result.boards]
    retries = sum(b.retries for b in result.boards)
    assert retries >= device.dropped  # every lost reply was asked again (garbled and late ones too, unless
    # a duplicate answer to an earlier retry arrived first)
    for b in result.boards:
        assert np.abs(b.proj_px - virtual.true_proj_px(b.board_id)).max() <= GRAY_BOUND_PX
    assert result.n_frames == projector.frames_shown == 18
    print(
        f"\nserial pty: {device.replies} replies, {device.dropped} dropped, {device.corrupted} corrupted, {device.late} late, "
        f"{retries} retries, all {len(boards)} boards within {GRAY_BOUND_PX} px"
    )
