"""Transports between the controller and the sensor boards: in-process (virtual rig) and serial.

A :class:`Transport` carries the lines of :mod:`lightscan.correct.protocol`: ``send`` one
request line (to every board: the radio broadcasts), ``receive`` the next reply line or
``None`` when none comes within the timeout. It does not interpret the lines; the
controller checks every one (checksum, sequence number, sensor count).

================== ================================================================================
transport          what it talks to
================== ================================================================================
InProcessTransport :class:`~lightscan.correct.protocol.BoardFirmware` objects in this process (the
                   virtual boards of :class:`~lightscan.sim.sensor_boards.VirtualSensorBoards`), with
                   optional link faults (:class:`LinkFaults`: lost, garbled and late replies,
                   boards that never answer) for testing the controller
SerialTransport    a serial port (pyserial; ``lightscan[hardware]``): the USB port of the base
                   station of the reference firmware, which bridges the lines to the boards' radios
================== ================================================================================
"""

from __future__ import annotations

import collections
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lightscan._core.errors import DeviceError, InputError
from lightscan._core.validation import as_rng, check_positive, check_range
from lightscan.correct.protocol import MAX_LINE, BoardFirmware
from lightscan.sim.sensor_boards import VirtualSensorBoards

__all__ = ["InProcessTransport", "LinkFaults", "SerialTransport", "Transport", "corrupt_line"]

#: Printable characters a corrupted character is replaced by.
_PRINTABLE = "".join(chr(c) for c in range(33, 127))


@runtime_checkable
class Transport(Protocol):
    """Carries protocol lines between the controller and every board."""

    def send(self, line: str) -> None:
        """Send one encoded request line (with its newline) to every board."""
        ...

    def receive(self, timeout_s: float) -> str | None:
        """The next received line (newline stripped), or ``None`` if none arrives within ``timeout_s``."""
        ...

    def close(self) -> None:
        """Release the link."""
        ...


@dataclass(frozen=True)
class LinkFaults:
    """Faults of a simulated link, drawn independently for every reply line.

    ============== ========================================================================
    attribute      meaning
    ============== ========================================================================
    drop           probability that a reply is lost
    corrupt        probability that one character of a reply is changed
    late           probability that a reply arrives only after the next request was sent
    dead_boards    ids of boards that never answer
    ============== ========================================================================

    Raises
    ------
    InputError
        Probabilities outside [0, 1].
    """

    drop: float = 0.0
    corrupt: float = 0.0
    late: float = 0.0
    dead_boards: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("drop", "corrupt", "late"):
            object.__setattr__(self, name, check_range(getattr(self, name), 0.0, 1.0, f"LinkFaults.{name}"))
        object.__setattr__(self, "dead_boards", tuple(int(b) for b in self.dead_boards))


def corrupt_line(line: str, rng: np.random.Generator) -> str:
    """``line`` with one character (before the newline) replaced by a different printable one."""
    body = line.rstrip("\n")
    if not body:
        return line
    i = int(rng.integers(len(body)))
    choices = _PRINTABLE.replace(body[i], "")
    c = choices[int(rng.integers(len(choices)))]
    return body[:i] + c + body[i + 1 :] + line[len(body) :]


class _FaultyLink:
    """Applies :class:`LinkFaults` to reply lines; holds late ones until the next request."""

    def __init__(self, faults: LinkFaults, rng: np.random.Generator) -> None:
        self.faults = faults
        self.rng = rng
        self.held: list[str] = []

    def release(self) -> list[str]:
        out, self.held = self.held, []
        return out

    def pass_reply(self, board_id: int, line: str) -> str | None:
        f = self.faults
        if board_id in f.dead_boards:
            return None
        draws = self.rng.random(3)
        if draws[0] < f.drop:
            return None
        if draws[1] < f.corrupt:
            line = corrupt_line(line, self.rng)
        if draws[2] < f.late:
            self.held.append(line)
            return None
        return line


class InProcessTransport:
    """Boards in this process: every request goes to each board's firmware, replies are queued.

    Parameters
    ----------
    firmwares : sequence of BoardFirmware
        The boards (distinct ids).
    faults : LinkFaults, optional
        Simulated link faults (none by default).
    rng : numpy.random.Generator or int or None
        Source of the faults.

    Raises
    ------
    InputError
        Wrong types or repeated board ids.

    Examples
    --------
    >>> from lightscan.correct.protocol import Request
    >>> fw = BoardFirmware(1, 4, lambda: np.array([10, 11, 12, 13]))
    >>> link = InProcessTransport([fw])
    >>> link.send(Request("CD", None, 5, "2").line())
    >>> link.receive(0.05)
    'R 1 5 10 11 12 13 *EB'
    >>> link.receive(0.05) is None
    True
    """

    def __init__(
        self,
        firmwares: Sequence[BoardFirmware],
        *,
        faults: LinkFaults | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        items = tuple(firmwares)
        for i, fw in enumerate(items):
            if not isinstance(fw, BoardFirmware):
                raise InputError(f"firmwares[{i}]: expected a BoardFirmware, got {type(fw).__name__}")
        ids = [fw.board_id for fw in items]
        if len(set(ids)) != len(ids):
            raise InputError(f"firmwares: expected distinct board ids, got {ids}")
        if faults is not None and not isinstance(faults, LinkFaults):
            raise InputError(f"faults: expected LinkFaults or None, got {type(faults).__name__}")
        self.firmwares = items
        self._link = _FaultyLink(LinkFaults() if faults is None else faults, as_rng(rng))
        self._queue: collections.deque[str] = collections.deque()
        self.lines_sent = 0

    @classmethod
    def for_virtual_boards(
        cls,
        boards: VirtualSensorBoards,
        *,
        faults: LinkFaults | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> InProcessTransport:
        """A transport to every board of a :class:`~lightscan.sim.sensor_boards.VirtualSensorBoards`."""
        if not isinstance(boards, VirtualSensorBoards):
            raise InputError(f"boards: expected VirtualSensorBoards, got {type(boards).__name__}")
        firmwares = [
            BoardFirmware(p.board.board_id, p.board.n_sensors, _sampler(boards, p.board.board_id))
            for p in boards.placements
        ]
        return cls(firmwares, faults=faults, rng=rng)

    def send(self, line: str) -> None:
        """Deliver ``line`` to every board; queue their replies (after late ones from earlier requests)."""
        self.lines_sent += 1
        self._queue.extend(x.rstrip("\n") for x in self._link.release())
        for fw in self.firmwares:
            for reply in fw.handle(line):
                passed = self._link.pass_reply(fw.board_id, reply)
                if passed is not None:
                    self._queue.append(passed.rstrip("\n"))

    def receive(self, timeout_s: float) -> str | None:
        """The next queued reply, ``None`` when the queue is empty (no waiting: nothing else can arrive)."""
        check_positive(timeout_s, "timeout_s", allow_zero=True)
        return self._queue.popleft() if self._queue else None

    def close(self) -> None:
        self._queue.clear()

    def __enter__(self) -> InProcessTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _sampler(boards: VirtualSensorBoards, board_id: int) -> Any:
    return lambda: boards.sample(board_id)


class SerialTransport:
    """A serial port speaking the line protocol (the base station of the reference firmware).

    Parameters
    ----------
    port : str
        Device name (``/dev/ttyUSB0``, ``COM3``) or a pyserial URL (``loop://``).
    baud : int
        Baud rate (115200 for the reference firmware).
    reset_wait_s : float
        Wait after opening the port (s), then drop whatever arrived: an Arduino restarts when
        its USB serial port is opened and listens again after its bootloader, about 2 s later.
        0 for devices that do not restart.

    Raises
    ------
    DeviceError
        pyserial is not installed, or the port cannot be opened.
    InputError
        A non-positive baud rate or a negative wait.
    """

    def __init__(self, port: str, baud: int = 115200, *, reset_wait_s: float = 2.0) -> None:
        check_positive(baud, "baud")
        wait = check_positive(reset_wait_s, "reset_wait_s", allow_zero=True)
        try:
            import serial
        except ImportError:
            raise DeviceError(
                "SerialTransport: pyserial is not installed; install lightscan with the hardware extra"
            ) from None
        try:
            self._serial = serial.serial_for_url(port, baudrate=int(baud), timeout=0.05, write_timeout=1.0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise DeviceError(f"port: cannot open {port!r} at {baud} baud ({exc})") from None
        self._serial_errors: tuple[type[BaseException], ...] = (serial.SerialException, OSError)
        self.port = port
        self.baud = int(baud)
        self._buffer = bytearray()
        if wait > 0:
            time.sleep(wait)
            self._serial.reset_input_buffer()

    def send(self, line: str) -> None:
        """Write one request line.

        Raises
        ------
        DeviceError
            The port failed.
        """
        try:
            self._serial.write(line.encode("ascii"))
            self._serial.flush()
        except self._serial_errors as exc:
            raise DeviceError(f"port {self.port!r}: write failed ({exc})") from None

    def receive(self, timeout_s: float) -> str | None:
        """The next line from the port (newline stripped), ``None`` after ``timeout_s`` without one.

        Bytes that are not ASCII come back as replacement characters (the controller finds the
        line garbled); an over-long line is cut at :data:`~lightscan.correct.protocol.MAX_LINE`
        plus a margin and returned as it is (garbled).

        Raises
        ------
        DeviceError
            The port failed.
        """
        deadline = time.monotonic() + check_positive(timeout_s, "timeout_s", allow_zero=True)
        limit = 2 * MAX_LINE
        while True:
            nl = self._buffer.find(b"\n")
            if nl >= 0 or len(self._buffer) >= limit:
                end = nl if nl >= 0 else limit
                raw = bytes(self._buffer[:end])
                del self._buffer[: end + (1 if nl >= 0 else 0)]
                return raw.decode("ascii", errors="replace").rstrip("\r")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                self._serial.timeout = min(remaining, 0.05)
                chunk = self._serial.read(max(1, self._serial.in_waiting))
            except self._serial_errors as exc:
                raise DeviceError(f"port {self.port!r}: read failed ({exc})") from None
            self._buffer.extend(chunk)

    def close(self) -> None:
        self._serial.close()

    def __enter__(self) -> SerialTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
