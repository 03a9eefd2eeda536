"""Result types of projector geometric correction: boards, per-board detections, one detection run.

=================== =====================================================================
type                what it holds
=================== =====================================================================
SensorBoard         a board's id, size (mm) and sensor positions in board coordinates (mm)
BoardDetection      per sensor of one board: projector coordinates (px), ok flags; the
                    board's status, the reason of a failure, retries, refinement used
DetectionResult     every board of one run, the projector size, the frames projected and
                    the run's duration at a 60 Hz projector (s); JSON files
=================== =====================================================================
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.files import atomic_write_text
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice

__all__ = ["DETECTION_FILE_VERSION", "BoardDetection", "DetectionResult", "SensorBoard"]

#: Version of the detection JSON file written by :meth:`DetectionResult.save_json`.
DETECTION_FILE_VERSION = 1
STATUSES = ("ok", "failed")


def _float_or_none(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


@dataclass(frozen=True, eq=False)
class BoardDetection:
    """What one board's sensors gave in one detection run.

    ================ ======= ==========================================================================
    attribute        unit    meaning
    ================ ======= ==========================================================================
    board_id         --      the board's id
    sensors_mm       mm      ``(K, 2)`` sensor positions in board coordinates
    proj_px          px      ``(K, 2)`` projector coordinates ``(u, v)`` of each sensor, NaN where
                             not read
    ok               --      ``(K,)`` bool: the sensor was read and decoded
    status           --      ``"ok"`` (every sensor read: usable) or ``"failed"`` (not to be used)
    reason           --      ``None`` when ok, else which sensor failed and why (dark, shadowed or
                             outside the image, contrast too low, no reply, garbled reply)
    retries          --      requests sent again to this board (lost, late or garbled replies)
    refined          --      phase refinement was used for the coordinates
    ================ ======= ==========================================================================

    Raises
    ------
    InputError
        Unknown status, an ok board without all sensors ok, a failed board without a reason,
        finite coordinates of a sensor not ok, negative retries.
    ShapeError
        ``sensors_mm``, ``proj_px`` or ``ok`` of inconsistent shapes.
    """

    board_id: int
    sensors_mm: np.ndarray
    proj_px: np.ndarray
    ok: np.ndarray
    status: Literal["ok", "failed"]
    reason: str | None
    retries: int = 0
    refined: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.board_id, bool) or not isinstance(self.board_id, (int, np.integer)):
            raise InputError(f"BoardDetection.board_id: expected an integer, got {self.board_id!r}")
        object.__setattr__(self, "board_id", int(self.board_id))
        s = np.array(self.sensors_mm, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != 2:
            raise ShapeError(f"BoardDetection.sensors_mm: expected shape (K, 2), got {s.shape}")
        k = s.shape[0]
        p = np.array(self.proj_px, dtype=np.float64)
        if p.shape != (k, 2):
            raise ShapeError(f"BoardDetection.proj_px: expected shape ({k}, 2), got {p.shape}")
        ok = np.array(self.ok)
        if ok.shape != (k,) or ok.dtype != np.bool_:
            raise ShapeError(f"BoardDetection.ok: expected a bool array of shape ({k},), got {ok.dtype} {ok.shape}")
        check_choice(self.status, STATUSES, "BoardDetection.status")
        if self.status == "ok" and not ok.all():
            raise InputError(f"BoardDetection.status: 'ok' needs every sensor ok, got ok={ok.tolist()}")
        if self.status == "ok" and self.reason is not None:
            raise InputError(f"BoardDetection.reason: expected None for an ok board, got {self.reason!r}")
        if self.status == "failed" and not (isinstance(self.reason, str) and self.reason):
            raise InputError(f"BoardDetection.reason: a failed board needs a reason, got {self.reason!r}")
        if np.isfinite(p[~ok]).any():
            raise InputError("BoardDetection.proj_px: expected NaN for the sensors that are not ok")
        if not np.isfinite(p[ok]).all():
            raise InputError("BoardDetection.proj_px: expected finite coordinates for the sensors that are ok")
        r = self.retries
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise InputError(f"BoardDetection.retries: expected an integer >= 0, got {r!r}")
        object.__setattr__(self, "retries", int(r))
        object.__setattr__(self, "refined", bool(self.refined))
        for a in (s, p, ok):
            a.setflags(write=False)
        object.__setattr__(self, "sensors_mm", s)
        object.__setattr__(self, "proj_px", p)
        object.__setattr__(self, "ok", ok)

    @property
    def n_sensors(self) -> int:
        return int(self.sensors_mm.shape[0])

    @property
    def usable(self) -> bool:
        """``status == "ok"``: every sensor was read, the board may be warped."""
        return self.status == "ok"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BoardDetection):
            return NotImplemented
        return (
            self.board_id == other.board_id
            and np.array_equal(self.sensors_mm, other.sensors_mm)
            and np.array_equal(self.proj_px, other.proj_px, equal_nan=True)
            and np.array_equal(self.ok, other.ok)
            and self.status == other.status
            and self.reason == other.reason
            and self.retries == other.retries
            and self.refined == other.refined
        )

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready data; NaN coordinates become ``null``."""
        return {
            "board_id": self.board_id,
            "sensors_mm": self.sensors_mm.tolist(),
            "proj_px": [[_float_or_none(x) for x in row] for row in self.proj_px.tolist()],
            "ok": self.ok.tolist(),
            "status": self.status,
            "reason": self.reason,
            "retries": self.retries,
            "refined": self.refined,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BoardDetection:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Not a mapping or a key missing.
        """
        if not isinstance(data, dict):
            raise InputError(f"BoardDetection: expected a mapping, got {type(data).__name__}")
        try:
            proj = [[np.nan if x is None else x for x in row] for row in data["proj_px"]]
            return cls(
                board_id=data["board_id"],
                sensors_mm=np.asarray(data["sensors_mm"], dtype=np.float64).reshape(-1, 2),
                proj_px=np.asarray(proj, dtype=np.float64).reshape(-1, 2),
                ok=np.asarray(data["ok"], dtype=bool),
                status=data["status"],
                reason=data["reason"],
                retries=data.get("retries", 0),
                refined=data.get("refined", False),
            )
        except KeyError as exc:
            raise InputError(f"BoardDetection: missing key {exc.args[0]!r}") from None


@dataclass(frozen=True)
class DetectionResult:
    """One detection run over every board.

    ==================== ======= ==================================================================
    attribute            unit    meaning
    ==================== ======= ==================================================================
    boards               --      one :class:`BoardDetection` per board, in the order asked
    projector_size       px      the projector's image size
    n_frames             --      frames projected (retries included; the same for 1 or 10 boards)
    duration_s_at_60hz   s       ``n_frames / 60`` plus the link's time for every message sent and
                                 received and every reply waited for in vain
    ==================== ======= ==================================================================

    Raises
    ------
    InputError
        Wrong types, repeated board ids, negative counts.
    """

    boards: tuple[BoardDetection, ...]
    projector_size: ImageSize
    n_frames: int
    duration_s_at_60hz: float

    def __post_init__(self) -> None:
        boards = tuple(self.boards)
        for i, b in enumerate(boards):
            if not isinstance(b, BoardDetection):
                raise InputError(f"DetectionResult.boards[{i}]: expected a BoardDetection, got {type(b).__name__}")
        ids = [b.board_id for b in boards]
        if len(set(ids)) != len(ids):
            raise InputError(f"DetectionResult.boards: expected distinct board ids, got {ids}")
        object.__setattr__(self, "boards", boards)
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(
                f"DetectionResult.projector_size: expected an ImageSize, got {type(self.projector_size).__name__}"
            )
        n = self.n_frames
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InputError(f"DetectionResult.n_frames: expected an integer >= 0, got {n!r}")
        object.__setattr__(self, "n_frames", int(n))
        d = float(self.duration_s_at_60hz)
        if not (math.isfinite(d) and d >= 0):
            raise InputError(f"DetectionResult.duration_s_at_60hz: expected a finite number >= 0, got {d!r}")
        object.__setattr__(self, "duration_s_at_60hz", d)

    def board(self, board_id: int) -> BoardDetection:
        """The detection of board ``board_id``.

        Raises
        ------
        InputError
            No board with that id.
        """
        for b in self.boards:
            if b.board_id == board_id:
                return b
        raise InputError(f"board_id: expected one of {[b.board_id for b in self.boards]}, got {board_id!r}")

    @property
    def usable(self) -> tuple[BoardDetection, ...]:
        """The boards whose status is ``"ok"``."""
        return tuple(b for b in self.boards if b.usable)

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": DETECTION_FILE_VERSION,
            "projector_size": self.projector_size.to_dict(),
            "n_frames": self.n_frames,
            "duration_s_at_60hz": self.duration_s_at_60hz,
            "boards": [b.to_dict() for b in self.boards],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DetectionResult:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        FileFormatError
            A version newer than this library reads.
        InputError
            Not a mapping or a key missing.
        """
        if not isinstance(data, dict):
            raise InputError(f"DetectionResult: expected a mapping, got {type(data).__name__}")
        version = data.get("version", DETECTION_FILE_VERSION)
        if not isinstance(version, int) or version > DETECTION_FILE_VERSION or version < 1:
            raise FileFormatError(
                f"version: expected a detection file version in 1..{DETECTION_FILE_VERSION}, got {version!r}"
            )
        try:
            return cls(
                boards=tuple(BoardDetection.from_dict(b) for b in data["boards"]),
                projector_size=ImageSize.from_dict(data["projector_size"]),
                n_frames=data["n_frames"],
                duration_s_at_60hz=data["duration_s_at_60hz"],
            )
        except KeyError as exc:
            raise InputError(f"DetectionResult: missing key {exc.args[0]!r}") from None

    def save_json(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
        """Write the result as JSON (atomically); return the path.

        Raises
        ------
        OutputExistsError
            ``path`` exists and ``overwrite`` is false.
        MissingFileError
            The folder of ``path`` does not exist.
        """
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"
        return atomic_write_text(path, text, overwrite=overwrite)

    @classmethod
    def load_json(cls, path: str | os.PathLike[str]) -> DetectionResult:
        """Read a file written by :meth:`save_json`.

        Raises
        ------
        MissingFileError
            No such file.
        FileFormatError
            Not JSON, or not a detection file of a known version.
        """
        p = Path(path)
        if not p.is_file():
            raise MissingFileError(f"path: the detection file {str(p)!r} does not exist")
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"path: {str(p)!r} is not a JSON detection file ({exc})") from None
        try:
            return cls.from_dict(data)
        except (InputError, ValueError, TypeError) as exc:
            if isinstance(exc, FileFormatError):
                raise
            raise FileFormatError(f"path: {str(p)!r} is not a valid detection file ({exc})") from None
