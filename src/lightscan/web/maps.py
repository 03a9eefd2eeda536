"""What the studio shows of a scan: colour-mapped maps with scale bars, contrast masks, points for WebGL."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan.cloud.depth_image import depth_range, depth_to_rgb

__all__ = [
    "MAP_KINDS",
    "ScanMaps",
    "load_scan_maps",
    "map_png",
    "mask_png",
    "points_payload",
    "scale_bar_height",
]

MapKind = Literal["projector_u", "projector_v", "contrast", "depth"]
#: The maps the studio draws, with their unit and colour map.
MAP_KINDS: dict[str, tuple[str, str, str]] = {
    "projector_u": ("projector column u", "px", "turbo"),
    "projector_v": ("projector row v", "px", "turbo"),
    "contrast": ("contrast", "DN", "viridis"),
    "depth": ("depth", "mm", "turbo"),
}
#: Height of the scale bar strip under a map, as a fraction of the map's width (at least 34 px).
SCALE_BAR_FRACTION = 0.1


def scale_bar_height(width: int) -> int:
    """Height (px) of the scale bar strip under a map ``width`` px wide: it scales with the map, so its
    labels stay readable when the page shows the map smaller."""
    return max(34, round(SCALE_BAR_FRACTION * width))


@dataclass(frozen=True, eq=False)
class ScanMaps:
    """Camera 0's decoded maps and point map of one scan folder.

    Attributes
    ----------
    decoded_valid : (H, W) bool
        Pixels the codec decoded.
    contrast : (H, W) float32
        White-black contrast (Gray codes) or twice the modulation (fringes), camera DN.
    u_proj, v_proj : (H, W) float or None
        Projector coordinates (px) of the axes the codec encodes.
    points_mm : (H, W, 3) float64
        Points in the scan's world frame (camera 0), mm.
    point_valid : (H, W) bool
        Pixels with a point.
    """

    decoded_valid: np.ndarray
    contrast: np.ndarray
    u_proj: np.ndarray | None
    v_proj: np.ndarray | None
    points_mm: np.ndarray
    point_valid: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.point_valid.shape[0]), int(self.point_valid.shape[1]))

    def mask(self, threshold: float | None) -> np.ndarray:
        """Pixels with a point and, when ``threshold`` is given, a contrast of at least ``threshold`` DN."""
        m = self.point_valid & self.decoded_valid
        if threshold is not None:
            m = m & (self.contrast >= np.float32(threshold))
        return m

    def contrast_limits(self) -> tuple[float, float]:
        """0 and the 99.9th percentile of the decoded pixels' contrast (the slider's range, DN)."""
        c = self.contrast[self.decoded_valid & np.isfinite(self.contrast)]
        hi = float(np.percentile(c, 99.9)) if c.size else 1.0
        return 0.0, max(hi, 1.0)


def load_scan_maps(folder: Path) -> ScanMaps:
    """Read ``cam0/decoded.npz`` and ``cam0/pointmap.npz`` of a scan folder.

    Raises
    ------
    MissingFileError
        A file is missing.
    FileFormatError
        A file lacks an array the studio needs.
    """
    arrays = {}
    for name in ("decoded", "pointmap"):
        path = folder / "cam0" / f"{name}.npz"
        if not path.is_file():
            raise MissingFileError(f"scan {folder.name!r}: expected cam0/{name}.npz, got no such file")
        with np.load(path, allow_pickle=False) as data:
            arrays[name] = {k: data[k] for k in data.files}
    dec, pm = arrays["decoded"], arrays["pointmap"]
    for key, src, label in (("valid", dec, "decoded"), ("points_mm", pm, "pointmap"), ("valid", pm, "pointmap")):
        if key not in src:
            raise FileFormatError(
                f"scan {folder.name!r}: expected array {key!r} in cam0/{label}.npz, got {sorted(src)}"
            )
    valid = dec["valid"].astype(bool)
    contrast = dec.get("contrast")
    if contrast is None:
        contrast = np.where(valid, np.float32(1.0), np.float32(0.0))
    return ScanMaps(
        decoded_valid=valid,
        contrast=np.asarray(contrast, dtype=np.float32),
        u_proj=dec.get("u_proj"),
        v_proj=dec.get("v_proj"),
        points_mm=np.asarray(pm["points_mm"], dtype=np.float64),
        point_valid=pm["valid"].astype(bool),
    )


def _encode_png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise FileFormatError(f"image: OpenCV could not encode a {rgb.shape} image as PNG")
    return buf.tobytes()


def _tick_text(value: float) -> str:
    if abs(value) >= 100:
        return f"{value:.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}"


def _scale_bar(width: int, lo: float, hi: float, unit: str, cmap: str) -> np.ndarray:
    """A strip ``(scale_bar_height(width), width, 3)``: the colour ramp from ``lo`` to ``hi`` with labelled ends."""
    height = scale_bar_height(width)
    k = height / 34.0  # everything scales with the strip
    strip = np.full((height, width, 3), 255, dtype=np.uint8)
    margin = round(6 * k)
    ramp_w = max(width - 2 * margin, 2)
    ramp_h = round(10 * k)
    ramp = np.linspace(lo, hi, ramp_w)[None, :].repeat(ramp_h, axis=0)
    top = round(4 * k)
    strip[top : top + ramp_h, margin : margin + ramp_w] = depth_to_rgb(
        ramp, np.ones_like(ramp, bool), vmin_mm=lo, vmax_mm=hi, cmap=cmap
    )
    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.4 * k, max(1, round(k))
    left = _tick_text(lo)
    mid = _tick_text(0.5 * (lo + hi))
    right = f"{_tick_text(hi)} {unit}"
    y = height - round(6 * k)
    cv2.putText(strip, left, (margin, y), font, scale, (0, 0, 0), thick, cv2.LINE_AA)
    (mw, _), _ = cv2.getTextSize(mid, font, scale, thick)
    cv2.putText(strip, mid, (width // 2 - mw // 2, y), font, scale, (0, 0, 0), thick, cv2.LINE_AA)
    (rw, _), _ = cv2.getTextSize(right, font, scale, thick)
    cv2.putText(strip, right, (max(width - margin - rw, 0), y), font, scale, (0, 0, 0), thick, cv2.LINE_AA)
    return strip


def map_png(maps: ScanMaps, kind: str, threshold: float | None = None) -> tuple[bytes, dict[str, float]]:
    """A colour-mapped map of ``kind`` with a scale bar under it, as PNG bytes, and its colour range.

    Parameters
    ----------
    maps : ScanMaps
    kind : {"projector_u", "projector_v", "contrast", "depth"}
    threshold : float, optional
        Contrast threshold (DN) of the mask; the contrast map always shows every decoded pixel.

    Returns
    -------
    png : bytes
        ``(H + scale_bar_height(W), W, 3)`` image; pixels outside the mask are black.
    limits : dict
        ``{"min": lo, "max": hi}`` of the colour ramp in the map's unit.

    Raises
    ------
    InputError
        An unknown ``kind``, or a projector axis the scan did not decode.
    """
    if kind not in MAP_KINDS:
        raise InputError(f"kind: expected one of {sorted(MAP_KINDS)}, got {kind!r}")
    _, unit, cmap = MAP_KINDS[kind]
    if kind == "contrast":
        values = maps.contrast
        mask = maps.decoded_valid & np.isfinite(values)
    elif kind == "depth":
        values = maps.points_mm[..., 2]
        mask = maps.mask(threshold)
    else:
        axis_map = maps.u_proj if kind == "projector_u" else maps.v_proj
        if axis_map is None:
            axis = "u" if kind == "projector_u" else "v"
            raise InputError(
                f"kind: expected a map the scan holds, got {kind!r} (the codec did not decode axis {axis})"
            )
        values = axis_map
        mask = maps.mask(threshold)
    values = np.asarray(values, dtype=np.float64)
    mask = mask & np.isfinite(values)
    if mask.any():
        lo, hi = depth_range(values, mask)
    else:
        lo, hi = 0.0, 1.0
    rgb = depth_to_rgb(values, mask, vmin_mm=lo, vmax_mm=hi, cmap=cmap)
    image = np.concatenate([rgb, _scale_bar(rgb.shape[1], lo, hi, unit, cmap)], axis=0)
    return _encode_png(image), {"min": float(lo), "max": float(hi)}


def mask_png(maps: ScanMaps, threshold: float | None) -> bytes:
    """The mask at ``threshold`` as a PNG: kept pixels white, decoded pixels below it red, the rest black."""
    keep = maps.mask(threshold)
    rgb = np.zeros((*maps.shape, 3), dtype=np.uint8)
    rgb[maps.point_valid & maps.decoded_valid & ~keep] = (200, 40, 40)
    rgb[keep] = 255
    return _encode_png(rgb)


def points_payload(maps: ScanMaps, threshold: float | None, max_points: int) -> tuple[bytes, int, int]:
    """The masked points as little-endian float32 ``x y z`` triples (mm), evenly decimated to ``max_points``.

    Returns
    -------
    payload : bytes
        ``3 * n * 4`` bytes.
    n : int
        Points sent.
    n_total : int
        Points in the mask before decimation.

    Raises
    ------
    InputError
        ``max_points`` below 1.
    """
    if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 1:
        raise InputError(f"max_points: expected a positive integer, got {max_points!r}")
    pts = maps.points_mm[maps.mask(threshold)]
    n_total = len(pts)
    if n_total > max_points:
        step = int(np.ceil(n_total / max_points))
        pts = pts[::step]
    out = np.ascontiguousarray(pts, dtype="<f4")
    return out.tobytes(), len(out), n_total
