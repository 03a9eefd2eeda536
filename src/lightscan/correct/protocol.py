"""The line protocol between the controller and the sensor boards (version 1).

Every message is one line of printable ASCII ending in ``\\n``: space-separated fields, then
a space, ``*`` and the CRC-8 of everything before that space as two upper-case hex digits
(polynomial 0x07, initial value 0, no reflection, no final xor: the check value of
``"123456789"`` is ``F4``). A line longer than :data:`MAX_LINE` characters, with a wrong
checksum or with fields that do not parse is garbled and is never used.

Requests, from the controller to the boards (``<addr>`` is ``*`` for every board or one
board's id; ``<seq>`` is 0..65535, new for every request, retries included):

============================ ====================================================================
request                      meaning
============================ ====================================================================
``HELLO <addr> <seq>``       who is there: every addressed board answers with ``H``
``ID <addr> <seq> W``        illumination detection, white frame shown: sample every sensor
``ID <addr> <seq> B``        illumination detection, black frame shown: sample every sensor
``CD <addr> <seq> <frame>``  coordinate detection, code frame ``<frame>`` shown: sample every
                             sensor
============================ ====================================================================

Replies, from a board (``<board>`` its id, ``<seq>`` that of the request answered):

=========================================== ======================================================
reply                                       meaning
=========================================== ======================================================
``H <board> <seq> <version> <n_sensors>``   the board speaks protocol ``<version>`` and has
                                            ``<n_sensors>`` sensors
``R <board> <seq> <v0> ... <vK-1>``         the readings of its K sensors (ADC counts, decimal)
=========================================== ======================================================

Example exchange (board 3, four sensors)::

    ID * 17 W *95
    R 3 17 812 807 799 815 *85

A board ignores
garbled requests and requests for other boards; a reply carrying an old ``<seq>`` is late
and is ignored by the controller, which re-asks a board (with a new ``<seq>``) whose reply
is missing or garbled, a bounded number of times. The per-sensor thresholds (mean of the
white and black readings) and the Gray-code decoding are applied by the controller to the
readings, so the same readings also serve the phase refinement.

:class:`BoardFirmware` is the board side in Python, line for line what the reference firmware
(``firmware/sensor_board/sensor_board.ino``) does; :class:`LinkTiming` is the time model of
the link used for the run's duration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive

__all__ = [
    "BROADCAST",
    "MAX_LINE",
    "PROTOCOL_VERSION",
    "BoardFirmware",
    "GarbledLine",
    "Hello",
    "LinkTiming",
    "Reply",
    "Request",
    "crc8",
    "decode_line",
    "encode_line",
    "parse_reply",
    "parse_request",
]

#: Version of the line protocol spoken here (sent in ``H`` replies).
PROTOCOL_VERSION = 1
#: Longest valid line, newline excluded (characters).
MAX_LINE = 120
#: ``<addr>`` of a request to every board.
BROADCAST = "*"
#: Largest sequence number; the next one is 0.
MAX_SEQ = 65535
REQUEST_KINDS = ("HELLO", "ID", "CD")


class GarbledLine(InputError):
    """A line that is too long, has a wrong checksum or fields that do not parse."""


def crc8(data: bytes) -> int:
    """CRC-8 with polynomial 0x07, initial value 0 (``crc8(b"123456789") == 0xF4``)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def encode_line(payload: str) -> str:
    """``payload`` with its checksum and the newline: ``"<payload> *<crc>\\n"``.

    Raises
    ------
    InputError
        ``payload`` not printable ASCII, or the line would exceed :data:`MAX_LINE`.

    Examples
    --------
    >>> encode_line("ID * 17 W")
    'ID * 17 W *95\\n'
    """
    if not payload or not payload.isascii() or not payload.isprintable() or "*" in payload.split(" ", 2)[-1]:
        raise InputError(f"payload: expected printable ASCII fields without '*' after the address, got {payload!r}")
    line = f"{payload} *{crc8(payload.encode('ascii')):02X}"
    if len(line) > MAX_LINE:
        raise InputError(f"payload: the line would have {len(line)} characters, at most {MAX_LINE} allowed")
    return line + "\n"


def decode_line(line: str | bytes) -> list[str]:
    """The fields of a received line whose checksum is right.

    Raises
    ------
    GarbledLine
        Not ASCII, too long, no checksum, or a checksum that does not match.
    """
    if isinstance(line, bytes):
        try:
            line = line.decode("ascii")
        except UnicodeDecodeError:
            raise GarbledLine(f"line: expected ASCII, got {line!r}") from None
    text = line.rstrip("\r\n")
    if len(text) > MAX_LINE or not text.isascii() or not text.isprintable():
        raise GarbledLine(f"line: expected at most {MAX_LINE} printable ASCII characters, got {text[:40]!r}")
    payload, sep, check = text.rpartition(" *")
    if not sep or len(check) != 2:
        raise GarbledLine(f"line: expected '<fields> *<crc8 hex>', got {text!r}")
    try:
        value = int(check, 16)
    except ValueError:
        raise GarbledLine(f"line: expected a hex checksum, got {check!r}") from None
    if value != crc8(payload.encode("ascii")):
        raise GarbledLine(f"line: checksum {check} does not match {payload!r}")
    return payload.split(" ")


def _int(field: str, name: str, lo: int, hi: int) -> int:
    if not field.isdigit():
        raise GarbledLine(f"{name}: expected a decimal integer, got {field!r}")
    v = int(field)
    if not lo <= v <= hi:
        raise GarbledLine(f"{name}: expected {lo}..{hi}, got {v}")
    return v


@dataclass(frozen=True)
class Request:
    """A request of the controller: ``kind`` ("HELLO", "ID", "CD"), address, sequence number and argument.

    ``address`` is a board id or ``None`` for every board; ``arg`` is ``"W"``/``"B"`` for ID,
    the frame number for CD, ``None`` for HELLO.
    """

    kind: Literal["HELLO", "ID", "CD"]
    address: int | None
    seq: int
    arg: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in REQUEST_KINDS:
            raise InputError(f"Request.kind: expected one of {REQUEST_KINDS}, got {self.kind!r}")
        if self.address is not None and not 0 <= self.address <= 254:
            raise InputError(f"Request.address: expected a board id 0..254 or None, got {self.address!r}")
        if not 0 <= self.seq <= MAX_SEQ:
            raise InputError(f"Request.seq: expected 0..{MAX_SEQ}, got {self.seq!r}")
        if self.kind == "ID" and self.arg not in ("W", "B"):
            raise InputError(f"Request.arg: expected 'W' or 'B' for ID, got {self.arg!r}")
        if self.kind == "CD" and not (isinstance(self.arg, str) and self.arg.isdigit()):
            raise InputError(f"Request.arg: expected a frame number for CD, got {self.arg!r}")
        if self.kind == "HELLO" and self.arg is not None:
            raise InputError(f"Request.arg: HELLO takes no argument, got {self.arg!r}")

    def line(self) -> str:
        """The encoded line (with checksum and newline)."""
        addr = BROADCAST if self.address is None else str(self.address)
        fields = [self.kind, addr, str(self.seq)] + ([] if self.arg is None else [self.arg])
        return encode_line(" ".join(fields))

    def addresses(self, board_id: int) -> bool:
        """The request is for board ``board_id``."""
        return self.address is None or self.address == board_id


def parse_request(line: str | bytes) -> Request:
    """The :class:`Request` of a received line.

    Raises
    ------
    GarbledLine
        A garbled line or one that is not a request.
    """
    f = decode_line(line)
    if len(f) < 3 or f[0] not in REQUEST_KINDS:
        raise GarbledLine(f"line: expected a request {REQUEST_KINDS}, got {' '.join(f)!r}")
    addr = None if f[1] == BROADCAST else _int(f[1], "address", 0, 254)
    seq = _int(f[2], "seq", 0, MAX_SEQ)
    want = 3 if f[0] == "HELLO" else 4
    if len(f) != want:
        raise GarbledLine(f"line: expected {want} fields for {f[0]}, got {len(f)}")
    try:
        return Request(f[0], addr, seq, f[3] if want == 4 else None)  # type: ignore[arg-type]
    except InputError as exc:
        raise GarbledLine(str(exc)) from None


@dataclass(frozen=True)
class Reply:
    """Readings of a board: ``board_id``, the ``seq`` answered and one value per sensor (counts)."""

    board_id: int
    seq: int
    values: tuple[int, ...]

    def line(self) -> str:
        return encode_line(" ".join(["R", str(self.board_id), str(self.seq), *map(str, self.values)]))


@dataclass(frozen=True)
class Hello:
    """A board's answer to HELLO: its id, the ``seq`` answered, protocol version and sensor count."""

    board_id: int
    seq: int
    version: int
    n_sensors: int

    def line(self) -> str:
        return encode_line(f"H {self.board_id} {self.seq} {self.version} {self.n_sensors}")


def parse_reply(line: str | bytes) -> Reply | Hello:
    """The :class:`Reply` or :class:`Hello` of a received line.

    Raises
    ------
    GarbledLine
        A garbled line or one that is not a reply.
    """
    f = decode_line(line)
    if len(f) < 3 or f[0] not in ("R", "H"):
        raise GarbledLine(f"line: expected a reply 'R' or 'H', got {' '.join(f)!r}")
    board = _int(f[1], "board", 0, 254)
    seq = _int(f[2], "seq", 0, MAX_SEQ)
    if f[0] == "H":
        if len(f) != 5:
            raise GarbledLine(f"line: expected 5 fields for H, got {len(f)}")
        return Hello(board, seq, _int(f[3], "version", 0, 255), _int(f[4], "n_sensors", 1, 64))
    if len(f) < 4:
        raise GarbledLine("line: expected at least one reading in R, got none")
    return Reply(board, seq, tuple(_int(x, "reading", 0, 65535) for x in f[3:]))


class BoardFirmware:
    """The board side of the protocol (what the reference firmware does), for virtual boards.

    Parameters
    ----------
    board_id : int
        The board's address.
    n_sensors : int
        Sensor count (the length of every ``R`` reply).
    sample : callable
        ``sample() -> (K,)`` integer readings of every sensor now.

    Examples
    --------
    >>> fw = BoardFirmware(3, 4, lambda: np.array([812, 807, 799, 815]))
    >>> fw.handle(Request("ID", None, 17, "W").line())
    ['R 3 17 812 807 799 815 *85\\n']
    >>> fw.handle("ID * 17 W *00\\n")  # garbled: ignored
    []
    """

    def __init__(self, board_id: int, n_sensors: int, sample: Callable[[], np.ndarray]) -> None:
        if not 0 <= int(board_id) <= 254:
            raise InputError(f"board_id: expected 0..254, got {board_id!r}")
        if not 1 <= int(n_sensors) <= 64:
            raise InputError(f"n_sensors: expected 1..64, got {n_sensors!r}")
        self.board_id = int(board_id)
        self.n_sensors = int(n_sensors)
        self._sample = sample

    def handle(self, line: str | bytes) -> list[str]:
        """Replies (encoded lines) to one received line: none for garbled lines or other boards' requests."""
        try:
            req = parse_request(line)
        except GarbledLine:
            return []
        if not req.addresses(self.board_id):
            return []
        if req.kind == "HELLO":
            return [Hello(self.board_id, req.seq, PROTOCOL_VERSION, self.n_sensors).line()]
        values = np.asarray(self._sample()).astype(np.int64).reshape(-1)
        if values.size != self.n_sensors:
            raise InputError(f"sample: expected {self.n_sensors} readings, got {values.size}")
        return [Reply(self.board_id, req.seq, tuple(int(v) for v in values)).line()]


@dataclass(frozen=True)
class LinkTiming:
    """Time model of the controller-to-boards link, for the run's duration.

    ===================== ======= ==================================================================
    attribute             unit    meaning
    ===================== ======= ==================================================================
    baud                  bit/s   serial rate between the controller and the base station
    bits_per_byte         --      10 for 8N1 framing
    request_latency_s     s       per request: radio transfer and the boards' sampling
    reply_slot_s          s       per reply line: the boards answer one after the other (the
                                  reference firmware staggers them 1 ms apart)
    reply_timeout_s       s       how long the controller waits for missing replies
    ===================== ======= ==================================================================

    ``duration = frames / frame_rate_hz + requests * request_latency + replies * reply_slot
    + line bytes * bits_per_byte / baud + timeouts * reply_timeout``: sequential, nothing
    overlapped (an upper bound of a real run).
    """

    baud: float = 115200.0
    bits_per_byte: int = 10
    request_latency_s: float = 0.002
    reply_slot_s: float = 0.001
    reply_timeout_s: float = 0.05

    def __post_init__(self) -> None:
        check_positive(self.baud, "LinkTiming.baud")
        if not isinstance(self.bits_per_byte, int) or self.bits_per_byte < 8:
            raise InputError(f"LinkTiming.bits_per_byte: expected an integer >= 8, got {self.bits_per_byte!r}")
        check_positive(self.request_latency_s, "LinkTiming.request_latency_s", allow_zero=True)
        check_positive(self.reply_slot_s, "LinkTiming.reply_slot_s", allow_zero=True)
        check_positive(self.reply_timeout_s, "LinkTiming.reply_timeout_s")

    def line_s(self, line: str) -> float:
        """Time to carry one line over the serial link (s)."""
        return len(line) * self.bits_per_byte / self.baud

    def duration_s(
        self,
        *,
        n_frames: int,
        request_bytes: int,
        reply_bytes: int,
        n_requests: int,
        n_replies: int,
        n_timeouts: int,
        frame_rate_hz: float = 60.0,
    ) -> float:
        """The modelled duration of a run (s) with a projector at ``frame_rate_hz`` (each frame one period)."""
        link = (request_bytes + reply_bytes) * self.bits_per_byte / self.baud
        total = (
            n_frames / check_positive(frame_rate_hz, "frame_rate_hz")
            + n_requests * self.request_latency_s
            + n_replies * self.reply_slot_s
        )
        total += link + n_timeouts * self.reply_timeout_s
        return float(total) if math.isfinite(total) else math.inf
