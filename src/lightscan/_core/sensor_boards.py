"""Projection boards with embedded light sensors: the board's size and where its sensors are (mm).

A :class:`SensorBoard` is data shared by projector geometric correction (which reads the
sensors, :mod:`lightscan.correct`) and the virtual rig (which places boards and simulates
what their sensors read, :mod:`lightscan.sim.sensor_boards`).

Board coordinates: origin at the board's top-left corner, ``x`` along the width (mm),
``y`` along the height (mm), ``z`` into the board: the lit face looks along ``-z``, so that seen
from the projector ``x`` runs right and ``y`` down, as image coordinates do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive

__all__ = ["DEFAULT_SENSOR_MARGIN_MM", "MAX_SENSORS", "SensorBoard"]

#: Inset of the default corner sensors from the board's edges (mm).
DEFAULT_SENSOR_MARGIN_MM = 5.0
#: Most sensors one board may carry (the analog inputs of the reference firmware's board: 8).
MAX_SENSORS = 8


@dataclass(frozen=True, eq=False)
class SensorBoard:
    """A planar projection board with light sensors at points of interest.

    ==================== ======= =================================================================
    attribute            unit    meaning
    ==================== ======= =================================================================
    board_id             --      the board's address in the protocol, 0..254
    width_mm, height_mm  mm      board size
    sensors_mm           mm      ``(K, 2)`` sensor positions ``(x, y)`` in board coordinates,
                                 K in 4..8; default the four corners inset by
                                 ``DEFAULT_SENSOR_MARGIN_MM``, in the order top-left, top-right,
                                 bottom-right, bottom-left
    ==================== ======= =================================================================

    Raises
    ------
    InputError
        A board id outside 0..254, non-positive sizes, fewer than 4 or more than 8 sensors,
        a sensor outside the board, or two sensors at the same place.
    ShapeError
        ``sensors_mm`` not of shape ``(K, 2)``.

    Examples
    --------
    >>> board = SensorBoard(3, 120.0, 90.0)
    >>> board.sensors_mm.tolist()
    [[5.0, 5.0], [115.0, 5.0], [115.0, 85.0], [5.0, 85.0]]
    """

    board_id: int
    width_mm: float
    height_mm: float
    sensors_mm: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        b = self.board_id
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 0 <= b <= 254:
            raise InputError(f"SensorBoard.board_id: expected an integer in 0..254, got {b!r}")
        object.__setattr__(self, "board_id", int(b))
        w = check_positive(self.width_mm, "SensorBoard.width_mm")
        h = check_positive(self.height_mm, "SensorBoard.height_mm")
        object.__setattr__(self, "width_mm", w)
        object.__setattr__(self, "height_mm", h)
        if self.sensors_mm is None:
            m = DEFAULT_SENSOR_MARGIN_MM
            if w <= 2 * m or h <= 2 * m:
                raise InputError(
                    f"SensorBoard: the default corner sensors need a board larger than {2 * m} mm on each side, "
                    f"got {w} x {h} mm"
                )
            pts = np.array([[m, m], [w - m, m], [w - m, h - m], [m, h - m]], dtype=np.float64)
        else:
            pts = np.array(self.sensors_mm, dtype=np.float64)
            if pts.ndim != 2 or pts.shape[1] != 2:
                raise ShapeError(f"SensorBoard.sensors_mm: expected shape (K, 2), got {pts.shape}")
        k = pts.shape[0]
        if not 4 <= k <= MAX_SENSORS:
            raise InputError(f"SensorBoard.sensors_mm: expected 4..{MAX_SENSORS} sensors, got {k}")
        if not np.all(np.isfinite(pts)):
            raise InputError("SensorBoard.sensors_mm: expected finite positions, got NaN or inf")
        inside = (pts[:, 0] >= 0) & (pts[:, 0] <= w) & (pts[:, 1] >= 0) & (pts[:, 1] <= h)
        if not inside.all():
            bad = int(np.flatnonzero(~inside)[0])
            raise InputError(
                f"SensorBoard.sensors_mm: sensor {bad} at {pts[bad].tolist()} mm is outside the {w} x {h} mm board"
            )
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1) + np.eye(k)
        if d.min() <= 0:
            raise InputError("SensorBoard.sensors_mm: expected distinct sensor positions, got two at the same place")
        pts.setflags(write=False)
        object.__setattr__(self, "sensors_mm", pts)

    @property
    def n_sensors(self) -> int:
        """Number of sensors K."""
        return int(self.sensors_mm.shape[0])

    def sensors_3d_mm(self) -> np.ndarray:
        """``(K, 3)`` sensor positions in board coordinates (``z = 0``)."""
        return np.column_stack([self.sensors_mm, np.zeros(self.n_sensors)])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SensorBoard):
            return NotImplemented
        return (
            self.board_id == other.board_id
            and self.width_mm == other.width_mm
            and self.height_mm == other.height_mm
            and np.array_equal(self.sensors_mm, other.sensors_mm)
        )

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        return {
            "board_id": self.board_id,
            "width_mm": self.width_mm,
            "height_mm": self.height_mm,
            "sensors_mm": self.sensors_mm.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SensorBoard:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Not a mapping, or a key missing (the message names it).
        """
        if not isinstance(data, dict):
            raise InputError(f"SensorBoard: expected a mapping, got {type(data).__name__}")
        try:
            return cls(int(data["board_id"]), data["width_mm"], data["height_mm"], data.get("sensors_mm"))  # type: ignore[arg-type]
        except KeyError as exc:
            raise InputError(
                f"SensorBoard: missing key {exc.args[0]!r} (expected board_id, width_mm, height_mm, sensors_mm)"
            ) from None
