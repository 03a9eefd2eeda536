"""The controller: show the correction frames once for every board and read every board's sensors.

:func:`detect_boards` runs the two steps of the protocol (:mod:`lightscan.correct.protocol`)
over a :class:`~lightscan.correct.transport.Transport`:

1. ``HELLO`` (no frame): every board answers with its protocol version and sensor count;
2. illumination detection: the white frame, ``ID * <seq> W``; the black frame, ``ID * <seq> B``;
3. coordinate detection: each Gray-code (and phase) frame, ``CD * <seq> <frame>``.

Each request is broadcast once per frame, so ten boards cost the frames of one. A board whose
reply is missing (lost, or garbled: a bad checksum or the wrong number of readings) is asked
again with a new sequence number while the frame is still shown, at most ``max_retries``
times; a reply that carries the sequence number of an earlier frame is late and ignored.
A board that still has no valid reply is reported failed with the reason and asked nothing
more. The readings are decoded per sensor (:meth:`CorrectionPatterns.decode`: threshold = mean
of white and black, contrast checks, Gray code to binary to projector px, optional phase
refinement); a board with any failed sensor is reported failed with every sensor's reason.

The contrast limits are in sensor counts. The defaults suit the reference firmware's 10-bit
readings with a few counts of noise (``SensorLightModel``'s 3 counts): 30 counts is 10 noise
standard deviations, so that no Gray-code bit of an accepted sensor is classified by noise;
12 counts (4 standard deviations) separates "no projector light at all" (shadow, outside the
image) from "too little"; a white reading below 9 counts (3 standard deviations above zero)
is "dark": the sensor sees not even the room's light.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.validation import check_positive
from lightscan.correct.model import BoardDetection, DetectionResult
from lightscan.correct.patterns import DEFAULT_BITS, DEFAULT_PHASE_STEPS, CorrectionPatterns, PatternParams
from lightscan.correct.protocol import (
    MAX_SEQ,
    PROTOCOL_VERSION,
    GarbledLine,
    Hello,
    LinkTiming,
    Reply,
    Request,
    parse_reply,
)
from lightscan.correct.transport import Transport
from lightscan.rig.devices import Projector

__all__ = [
    "DEFAULT_DARK_COUNTS",
    "DEFAULT_MIN_CONTRAST_COUNTS",
    "DEFAULT_SHADOW_CONTRAST_COUNTS",
    "DetectionSettings",
    "detect_boards",
]

#: Smallest accepted white - black of a sensor (counts): 10 standard deviations of 3 counts of noise.
DEFAULT_MIN_CONTRAST_COUNTS = 30.0
#: Below this white - black (counts) a sensor gets no projector light (4 standard deviations).
DEFAULT_SHADOW_CONTRAST_COUNTS = 12.0
#: A white reading below this (counts) sees no light at all, not even the room's (3 standard deviations).
DEFAULT_DARK_COUNTS = 9.0


@dataclass(frozen=True)
class DetectionSettings:
    """How the controller reads the boards.

    ====================== ======= ==================================================================
    attribute              unit    meaning
    ====================== ======= ==================================================================
    min_contrast_counts    counts  smallest accepted white - black of a sensor
    shadow_contrast_counts counts  below it: shadowed or outside the image
    dark_counts            counts  a white reading below it: dark (covered or not connected)
    max_retries            --      times a board is asked again per request before it fails
    settle_s               s       wait after showing a frame before sampling (real projectors)
    timing                 --      the link's time model (:class:`LinkTiming`) for the duration
    ====================== ======= ==================================================================

    Raises
    ------
    InputError
        Non-positive contrasts, a shadow limit above the contrast limit, negative retries.
    """

    min_contrast_counts: float = DEFAULT_MIN_CONTRAST_COUNTS
    shadow_contrast_counts: float = DEFAULT_SHADOW_CONTRAST_COUNTS
    dark_counts: float = DEFAULT_DARK_COUNTS
    max_retries: int = 3
    settle_s: float = 0.0
    timing: LinkTiming = field(default_factory=LinkTiming)

    def __post_init__(self) -> None:
        lo = check_positive(self.shadow_contrast_counts, "shadow_contrast_counts", allow_zero=True)
        hi = check_positive(self.min_contrast_counts, "min_contrast_counts")
        if lo > hi:
            raise InputError(
                f"shadow_contrast_counts: expected at most min_contrast_counts = {hi}, got {self.shadow_contrast_counts}"
            )
        check_positive(self.dark_counts, "dark_counts", allow_zero=True)
        r = self.max_retries
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise InputError(f"max_retries: expected an integer >= 0, got {r!r}")
        check_positive(self.settle_s, "settle_s", allow_zero=True)
        if not isinstance(self.timing, LinkTiming):
            raise InputError(f"timing: expected a LinkTiming, got {type(self.timing).__name__}")


@dataclass
class _BoardState:
    board: SensorBoard
    samples: np.ndarray
    retries: int = 0
    failure: str | None = None


@dataclass
class _LinkStats:
    request_bytes: int = 0
    reply_bytes: int = 0
    n_requests: int = 0
    n_replies: int = 0
    n_timeouts: int = 0


class _Controller:
    def __init__(self, states: dict[int, _BoardState], transport: Transport, settings: DetectionSettings) -> None:
        self.states = states
        self.transport = transport
        self.settings = settings
        self.stats = _LinkStats()
        self._seq = 0

    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = (self._seq + 1) % (MAX_SEQ + 1)
        return seq

    def _send(self, request: Request) -> None:
        line = request.line()
        self.stats.request_bytes += len(line)
        self.stats.n_requests += 1
        self.transport.send(line)

    def active(self) -> list[int]:
        return [b for b, s in self.states.items() if s.failure is None]

    def exchange(self, kind: str, arg: str | None, what: str) -> dict[int, Reply | Hello]:
        """One request to every active board, retried per board; the valid replies by board id."""
        pending = set(self.active())
        if not pending:
            return {}
        seq = self._next_seq()
        valid_seqs = {b: {seq} for b in pending}
        attempts = dict.fromkeys(pending, 0)
        notes = {b: [] for b in pending}  # type: dict[int, list[str]]
        garbled = 0
        got: dict[int, Reply | Hello] = {}
        self._send(Request(kind, None, seq, arg))  # type: ignore[arg-type]
        timeout = self.settings.timing.reply_timeout_s
        while pending:
            line = self.transport.receive(timeout)
            if line is None:
                self.stats.n_timeouts += 1
                for b in sorted(pending):
                    attempts[b] += 1
                    if attempts[b] > self.settings.max_retries:
                        detail = "; ".join(dict.fromkeys(notes[b]))
                        extra = f" ({detail})" if detail else ""
                        if garbled:
                            extra += f" ({garbled} garbled line{'s' if garbled > 1 else ''} received meanwhile)"
                        self.states[b].failure = (
                            f"no reply to {what} after {self.settings.max_retries} retries{extra}"
                            if not notes[b]
                            else f"garbled reply to {what} after {self.settings.max_retries} retries{extra}"
                        )
                        pending.discard(b)
                        continue
                    self.states[b].retries += 1
                    retry_seq = self._next_seq()
                    valid_seqs[b].add(retry_seq)
                    self._send(Request(kind, b, retry_seq, arg))  # type: ignore[arg-type]
                continue
            self.stats.reply_bytes += len(line) + 1
            self.stats.n_replies += 1
            try:
                reply = parse_reply(line)
            except GarbledLine:
                garbled += 1
                continue
            b = reply.board_id
            if b not in pending or reply.seq not in valid_seqs[b]:
                continue  # late (an earlier frame's), a duplicate, or a board not asked
            want_hello = kind == "HELLO"
            if isinstance(reply, Hello) != want_hello:
                notes[b].append(f"a {'reading' if want_hello else 'HELLO'} reply came instead")
                continue
            if isinstance(reply, Reply) and len(reply.values) != self.states[b].board.n_sensors:
                notes[b].append(f"{len(reply.values)} readings for {self.states[b].board.n_sensors} sensors")
                continue
            got[b] = reply
            pending.discard(b)
        return got


def detect_boards(
    boards: Sequence[SensorBoard],
    transport: Transport,
    projector: Projector,
    *,
    bits: int = DEFAULT_BITS,
    refine: bool = False,
    phase_steps: int = DEFAULT_PHASE_STEPS,
    settings: DetectionSettings | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> DetectionResult:
    """Projector coordinates of every sensor of every board, from one run of the correction frames.

    Parameters
    ----------
    boards : sequence of SensorBoard
        The boards to read (distinct ids); their sensor counts must match the boards' replies.
    transport : Transport
        The link to the boards.
    projector : Projector
        Shows the frames (its size is the projector size of the result).
    bits : int
        Gray-code frames per axis (8: stripes of 4 px on a 1024 px axis).
    refine : bool
        Add ``phase_steps`` phase-shift frames per axis for sub-pixel coordinates.
    phase_steps : int
        Phase steps per axis when refining.
    settings : DetectionSettings, optional
        Contrast limits, retries, settling time, the link's time model.
    progress : callable, optional
        ``progress(frames_done, frames_total)`` after every frame.

    Returns
    -------
    DetectionResult
        One :class:`BoardDetection` per board in the order given; ``n_frames`` the frames
        shown; ``duration_s_at_60hz`` from :class:`LinkTiming` (frames at the timing's frame
        rate, 60 Hz by default, plus every line carried and every reply timeout).

    Raises
    ------
    InputError
        No boards, repeated ids, wrong types, bad pattern parameters.
    DeviceError
        The transport or the projector failed.

    Examples
    --------
    >>> import math
    >>> from lightscan._core.types import ImageSize
    >>> from lightscan.sim import VirtualProjector, default_rig_model
    >>> from lightscan.sim.sensor_boards import PlacedBoard, VirtualSensorBoards, board_pose
    >>> from lightscan.correct.transport import InProcessTransport
    >>> rig = default_rig_model(projector_size=ImageSize(1024, 768))
    >>> board = SensorBoard(1, 120.0, 90.0)
    >>> pose = board_pose(rig, board, centre_px=(400, 380), distance_mm=500, tilt_rad=math.radians(30))
    >>> projector = VirtualProjector(rig.projector.size)
    >>> virtual = VirtualSensorBoards(rig, projector, [PlacedBoard(board, pose)], rng=0)
    >>> result = detect_boards([board], InProcessTransport.for_virtual_boards(virtual), projector)
    >>> result.n_frames, result.boards[0].status
    (18, 'ok')
    >>> bool(abs(result.boards[0].proj_px - virtual.true_proj_px(1)).max() <= 4)
    True
    """
    items = tuple(boards)
    if not items:
        raise InputError("boards: expected at least one SensorBoard, got none")
    for i, b in enumerate(items):
        if not isinstance(b, SensorBoard):
            raise InputError(f"boards[{i}]: expected a SensorBoard, got {type(b).__name__}")
    ids = [b.board_id for b in items]
    if len(set(ids)) != len(ids):
        raise InputError(f"boards: expected distinct board ids, got {ids}")
    if not isinstance(transport, Transport):
        raise InputError(f"transport: expected a Transport (send, receive, close), got {type(transport).__name__}")
    if not isinstance(projector, Projector):
        raise InputError(f"projector: expected a Projector (size, show), got {type(projector).__name__}")
    settings = DetectionSettings() if settings is None else settings
    if not isinstance(settings, DetectionSettings):
        raise InputError(f"settings: expected DetectionSettings or None, got {type(settings).__name__}")
    patterns = CorrectionPatterns(PatternParams(projector.size, bits=bits, refine=refine, phase_steps=phase_steps))
    labels = patterns.frame_labels()
    states = {b.board_id: _BoardState(b, np.full((b.n_sensors, patterns.n_frames), np.nan)) for b in items}
    ctl = _Controller(states, transport, settings)

    for board_id, hello in ctl.exchange("HELLO", None, "HELLO").items():
        assert isinstance(hello, Hello)
        state = states[board_id]
        if hello.version != PROTOCOL_VERSION:
            state.failure = f"the board speaks protocol version {hello.version}, expected {PROTOCOL_VERSION}"
        elif hello.n_sensors != state.board.n_sensors:
            state.failure = f"the board has {hello.n_sensors} sensors, its description {state.board.n_sensors}"

    frames = patterns.generate()
    n_shown = 0
    for t, frame in enumerate(frames):
        if not ctl.active():
            break
        projector.show(frame)
        n_shown += 1
        if settings.settle_s > 0:
            time.sleep(settings.settle_s)
        if t == patterns.white_index:
            kind, arg, what = "ID", "W", "ID W (white frame)"
        elif t == patterns.black_index:
            kind, arg, what = "ID", "B", "ID B (black frame)"
        else:
            kind, arg, what = "CD", str(t), f"CD frame {t} ({labels[t]})"
        for board_id, reply in ctl.exchange(kind, arg, what).items():
            assert isinstance(reply, Reply)
            states[board_id].samples[:, t] = reply.values
        if progress is not None:
            progress(t + 1, patterns.n_frames)

    detections = [_board_detection(states[b.board_id], patterns, settings, refine) for b in items]
    duration = settings.timing.duration_s(
        n_frames=n_shown,
        request_bytes=ctl.stats.request_bytes,
        reply_bytes=ctl.stats.reply_bytes,
        n_requests=ctl.stats.n_requests,
        n_replies=ctl.stats.n_replies,
        n_timeouts=ctl.stats.n_timeouts,
    )
    return DetectionResult(tuple(detections), projector.size, n_shown, duration)


def _board_detection(
    state: _BoardState, patterns: CorrectionPatterns, settings: DetectionSettings, refine: bool
) -> BoardDetection:
    board = state.board
    k = board.n_sensors
    if state.failure is not None:
        return BoardDetection(
            board.board_id,
            board.sensors_mm,
            np.full((k, 2), np.nan),
            np.zeros(k, dtype=bool),
            "failed",
            state.failure,
            state.retries,
            refine,
        )
    decoded = patterns.decode(
        state.samples,
        min_contrast=settings.min_contrast_counts,
        shadow_contrast=settings.shadow_contrast_counts,
        dark_level=settings.dark_counts,
    )
    reasons = [r for r in decoded.reasons if r is not None]
    return BoardDetection(
        board.board_id,
        board.sensors_mm,
        decoded.proj_px,
        decoded.ok,
        "ok" if not reasons else "failed",
        "; ".join(reasons) if reasons else None,
        state.retries,
        refine,
    )
