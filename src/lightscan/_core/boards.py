"""Calibration board descriptions: the printed target's kind, feature counts and spacing (mm).

A :class:`Board` is data shared by the calibration (which finds it in images, see
:mod:`lightscan.calibrate.boards`) and the virtual rig (which renders it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_choice, check_positive

__all__ = ["BOARD_KINDS", "Board", "BoardKind"]

BoardKind = Literal["checkerboard", "circles", "asymmetric_circles", "charuco"]
BOARD_KINDS = ("checkerboard", "circles", "asymmetric_circles", "charuco")


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Parameters
    ----------
    kind : {"checkerboard", "circles", "asymmetric_circles", "charuco"}
    columns, rows : int
        Feature counts (see the module table): inner corners, circles or squares.
    pitch_mm : float
        Feature spacing in mm (square side for checkerboards and ChArUco boards).
    marker_mm : float or None
        ChArUco only: side of the ArUco markers (mm), smaller than ``pitch_mm``.
    dictionary : str
        ChArUco only: name of an OpenCV predefined ArUco dictionary.

    Raises
    ------
    InputError
        Unknown kind, counts below the minimum, non-positive sizes, unknown dictionary.

    Examples
    --------
    >>> board = Board("checkerboard", 13, 9, 10.0)
    >>> board.object_points().shape
    (117, 3)
    """

    kind: BoardKind
    columns: int
    rows: int
    pitch_mm: float
    marker_mm: float | None = None
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        check_choice(self.kind, BOARD_KINDS, "Board.kind")
        low = 3 if self.kind == "charuco" else 2
        for name in ("columns", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise InputError(f"Board.{name}: expected an integer >= {low}, got {value!r}")
            object.__setattr__(self, name, int(value))
        object.__setattr__(self, "pitch_mm", check_positive(self.pitch_mm, "Board.pitch_mm"))
        if self.kind == "charuco":
            if self.marker_mm is None:
                raise InputError("Board.marker_mm: a ChArUco board needs the marker side in mm, got None")
            m = check_positive(self.marker_mm, "Board.marker_mm")
            if m >= self.pitch_mm:
                raise InputError(f"Board.marker_mm: expected less than pitch_mm = {self.pitch_mm} mm, got {m}")
            object.__setattr__(self, "marker_mm", m)
            if not isinstance(self.dictionary, str) or not hasattr(cv2.aruco, self.dictionary):
                raise InputError(
                    f"Board.dictionary: expected an OpenCV ArUco dictionary name such as 'DICT_4X4_50', "
                    f"got {self.dictionary!r}"
                )
            n_markers = (self.columns * self.rows) // 2
            dict_size = int(self.dictionary.rsplit("_", 1)[-1]) if self.dictionary[-1].isdigit() else None
            if dict_size is not None and n_markers > dict_size:
                raise InputError(
                    f"Board.dictionary: {self.dictionary} has {dict_size} markers, the board needs {n_markers}"
                )
        elif self.marker_mm is not None:
            raise InputError(f"Board.marker_mm: only ChArUco boards have markers, got {self.marker_mm!r}")

    # -- geometry -------------------------------------------------------------------------------------------------------
    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's ``patternSize`` ``(per row, per column)``; for ChArUco the inner-corner counts."""
        if self.kind == "charuco":
            return (self.columns - 1, self.rows - 1)
        return (self.columns, self.rows)

    @property
    def n_points(self) -> int:
        """Number of features of the whole board."""
        c, r = self.pattern_size
        return c * r

    def object_points(self) -> np.ndarray:
        """Feature positions ``(N, 3)`` in the board frame (mm), in OpenCV's detection order.

        Checkerboards and symmetric grids: row by row, ``(i * pitch, j * pitch, 0)``.
        Asymmetric grids: ``((2 i + j mod 2) * pitch, j * pitch, 0)`` for circle ``i`` of row ``j``.
        ChArUco: the inner chessboard corners, ``((i + 1) * pitch, (j + 1) * pitch, 0)``
        (ids row by row), the board's top-left square corner at the origin.
        """
        c, r = self.pattern_size
        j, i = np.mgrid[0:r, 0:c]
        if self.kind == "asymmetric_circles":
            x = (2 * i + j % 2) * self.pitch_mm
        elif self.kind == "charuco":
            x, j = (i + 1) * self.pitch_mm, j + 1
        else:
            x = i * self.pitch_mm
        pts = np.stack([x.ravel(), (j * self.pitch_mm).ravel(), np.zeros(c * r)], axis=1)
        return pts.astype(np.float64)

    def extent_mm(self) -> tuple[float, float, float, float]:
        """Bounds ``(x_min, x_max, y_min, y_max)`` of the printed pattern (mm), including its outer squares/circles."""
        p = self.pitch_mm
        if self.kind == "charuco":
            return (0.0, self.columns * p, 0.0, self.rows * p)
        pts = self.object_points()
        pad = p if self.kind == "checkerboard" else 0.5 * p
        return (
            float(pts[:, 0].min() - pad),
            float(pts[:, 0].max() + pad),
            float(pts[:, 1].min() - pad),
            float(pts[:, 1].max() + pad),
        )

    def circle_radius_mm(self) -> float:
        """Radius of the printed circles (mm) of circle grids: 0.3 pitch (symmetric) or 0.35 pitch (asymmetric)."""
        if self.kind == "circles":
            return 0.3 * self.pitch_mm
        if self.kind == "asymmetric_circles":
            return 0.35 * self.pitch_mm
        raise InputError(f"Board.kind: circle radius asked of a {self.kind!r} board")

    def aruco_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco board (board units mm)."""
        if self.kind != "charuco":
            raise InputError(f"Board.kind: expected 'charuco' for an ArUco board, got {self.kind!r}")
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        assert self.marker_mm is not None  # validated in __post_init__ for ChArUco boards
        return cv2.aruco.CharucoBoard((self.columns, self.rows), self.pitch_mm, self.marker_mm, dictionary)

    def describe(self) -> str:
        """One line such as ``checkerboard 13x9, 10 mm``."""
        return f"{self.kind} {self.columns}x{self.rows}, {self.pitch_mm:g} mm"

    # -- files ----------------------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "kind": self.kind,
            "columns": self.columns,
            "rows": self.rows,
            "pitch_mm": self.pitch_mm,
        }
        if self.kind == "charuco":
            data["marker_mm"] = self.marker_mm
            data["dictionary"] = self.dictionary
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Board:
        if not isinstance(data, dict):
            raise InputError(f"Board: expected a mapping, got {type(data).__name__}")
        try:
            return cls(
                data["kind"],
                data["columns"],
                data["rows"],
                data["pitch_mm"],
                data.get("marker_mm"),
                data.get("dictionary", "DICT_4X4_50"),
            )
        except KeyError as exc:
            raise InputError(f"Board: missing key {exc.args[0]!r} (expected kind, columns, rows, pitch_mm)") from None
