"""Random speckle (Kinect-style light coding): one dot pattern, matched against a reference capture.

The projector shows one frame of random square dots (``dot_fraction`` of the
``dot_size_px`` cells lit, from the integer ``pattern_seed``, so the pattern is a
parameter). Decoding matches every camera pixel's ``block_size_px`` block against a
**reference** image along its row (the epipolar direction of a rectified, horizontally
offset pair) by zero-mean normalized cross-correlation (ZNCC, the StereoBM-like box-filter
form: all disparities at once, one box filter per disparity), keeps the best disparity
``d`` (the pixel's block is found at column ``x + d`` of the reference), refines it by the
vertex of a parabola through the scores at ``d - 1, d, d + 1`` and reads the projector
column from the reference's own column map: ``u = u_ref(x + d, y)`` (linear along the row).

The reference (:class:`SpeckleReference`) is data, not a parameter, and is never part
of ``to_dict``:

- **self-reference** (the default, :meth:`SpeckleReference.self_reference`): the
  projector's own pattern, the projector as its own camera, with ``u_ref`` the column
  itself. Correct only for captures in the projector's row geometry (the projector looking
  at itself, or a camera image rectified to the projector with the same pixel scale).
- **a reference-plane capture** (:meth:`SpeckleReference.from_plane`): the camera's image
  of the pattern on a plane at a known pose (distance ``Z0``), with ``u_ref`` from the
  calibrated rig (each pixel's ray meets the plane, the point projected into the
  projector). Pass it as ``SpeckleCodec(params, reference=...)``,
  ``codec_from_name("speckle", size, reference=...)`` or ``decode(..., reference=...)``.
  The reference relation of a fronto-parallel rectified pair gives the depth straight from
  the disparity: ``Z = Z0 / (1 + Z0 d / (f b))`` (:func:`reference_plane_depth`; a verged
  rig needs the column map, which the codec's ``u_proj`` uses).

Validity: the block wholly inside the capture and the reference (a margin of
``block_size_px // 2`` columns at the left and right is never matched), ZNCC of the best
match >= ``min_score``, the best match not at the end of the search range, and texture
in the block (its standard deviation >= ``min_block_std_dn``).
``contrast`` is the block's standard deviation (DN); ``uncertainty_px`` is not estimated.

Examples
--------
>>> codec = SpeckleCodec(SpeckleParams(ImageSize(64, 48)))
>>> corr = codec.decode(codec.generate())
>>> float(corr.valid.mean())  # 5 columns each side: the 11 px blocks reach past the image
0.84375
>>> bool(abs(corr.u_proj[20, 30] - 30) < 0.5)
True
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_int
from lightscan.geometry.light_plane import Plane, ray_plane_points
from lightscan.geometry.rig_model import RigModel
from lightscan.patterns._base import Codec
from lightscan.patterns._params import params_from_dict, params_to_dict

__all__ = [
    "SpeckleCodec",
    "SpeckleParams",
    "SpeckleReference",
    "match_rows",
    "reference_plane_depth",
    "speckle_pattern",
]

#: Sequence check (the codec has no reference frames): a speckle capture varies by at least this much (DN)
#: between its sampled pixels.
MIN_SPREAD_DN = 4.0


def _num(value: Any, name: str, lo: float, hi: float | None = None) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not np.isfinite(value)
        or value < lo
        or (hi is not None and value > hi)
    ):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise InputError(f"{name}: expected a number {rng}, got {value!r}")
    return float(value)


def speckle_pattern(size: ImageSize, dot_fraction: float, dot_size_px: int, seed: int) -> np.ndarray:
    """The ``(Hp, Wp)`` uint8 dot pattern: cells of ``dot_size_px`` px lit (255) with probability ``dot_fraction``."""
    h, w = size.shape
    cells = np.random.default_rng(seed).random((-(-h // dot_size_px), -(-w // dot_size_px))) < dot_fraction
    lit = np.repeat(np.repeat(cells, dot_size_px, axis=0), dot_size_px, axis=1)[:h, :w]
    return np.where(lit, 255, 0).astype(np.uint8)


@dataclass(frozen=True)
class SpeckleParams:
    """Parameters of the random speckle codec.

    Attributes
    ----------
    projector_size : ImageSize
        Projector image size (px).
    dot_fraction : float
        Fraction of the cells lit, in (0, 1).
    dot_size_px : int
        Side of one dot cell (projector px).
    pattern_seed : int
        Integer that fixes the pattern (part of the layout: the same seed gives the same frame).
    block_size_px : int
        Odd side of the matching block (camera px), >= 3.
    min_disparity_px, max_disparity_px : int
        Search range of ``d`` (camera px; the block at ``x`` is looked for at ``x + d`` of the reference).
    min_score : float
        Least ZNCC of a valid match, in (0, 1).
    min_block_std_dn : float
        Least standard deviation (DN) of a valid pixel's block (texture).
    """

    projector_size: ImageSize
    dot_fraction: float = 0.35
    dot_size_px: int = 1
    pattern_seed: int = 0
    block_size_px: int = 11
    min_disparity_px: int = -32
    max_disparity_px: int = 32
    min_score: float = 0.7
    min_block_std_dn: float = 2.0

    def __post_init__(self) -> None:
        if not isinstance(self.projector_size, ImageSize):
            raise InputError(f"projector_size: expected an ImageSize, got {type(self.projector_size).__name__}")
        f = _num(self.dot_fraction, "dot_fraction", 0.0, 1.0)
        if not 0 < f < 1:
            raise InputError(f"dot_fraction: expected a number in (0, 1), got {self.dot_fraction!r}")
        object.__setattr__(self, "dot_fraction", f)
        object.__setattr__(self, "dot_size_px", check_int(self.dot_size_px, "dot_size_px", 1))
        object.__setattr__(self, "pattern_seed", check_int(self.pattern_seed, "pattern_seed", 0))
        b = check_int(self.block_size_px, "block_size_px", 3)
        if b % 2 == 0:
            raise InputError(f"block_size_px: expected an odd integer >= 3, got {b}")
        object.__setattr__(self, "block_size_px", b)
        lo = check_int(self.min_disparity_px, "min_disparity_px")
        hi = check_int(self.max_disparity_px, "max_disparity_px")
        if hi - lo < 2:
            raise InputError(
                f"max_disparity_px: expected at least min_disparity_px + 2 ({lo + 2}), got {hi} (min {lo})"
            )
        object.__setattr__(self, "min_disparity_px", lo)
        object.__setattr__(self, "max_disparity_px", hi)
        s = _num(self.min_score, "min_score", 0.0, 1.0)
        if not 0 < s < 1:
            raise InputError(f"min_score: expected a number in (0, 1), got {self.min_score!r}")
        object.__setattr__(self, "min_score", s)
        object.__setattr__(self, "min_block_std_dn", _num(self.min_block_std_dn, "min_block_std_dn", 0.0))

    def to_dict(self) -> dict[str, Any]:
        return params_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SpeckleParams:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Unknown keys, a missing projector size or invalid values.
        """
        return params_from_dict(cls, data)


@dataclass(frozen=True)
class SpeckleReference:
    """A reference image of the speckle pattern and the projector column of each of its pixels.

    Attributes
    ----------
    image : (H, W) array
        The reference capture (DN; grey).
    u_proj : (H, W) float64
        Projector column seen at each reference pixel (px; NaN where unknown).
    distance_mm : float or None
        Distance ``Z0`` of the reference plane (mm), if it is one.
    """

    image: np.ndarray = field(repr=False)
    u_proj: np.ndarray = field(repr=False)
    distance_mm: float | None = None

    def __post_init__(self) -> None:
        image = np.asarray(self.image)
        if image.ndim == 3 and image.shape[2] == 3:
            from lightscan._core.colour import rgb_to_grey

            image = rgb_to_grey(image)
        if image.ndim != 2 or not (np.issubdtype(image.dtype, np.integer) or np.issubdtype(image.dtype, np.floating)):
            raise ShapeError(f"image: expected a (H, W) grey image of numbers, got {image.shape} {image.dtype}")
        u = np.asarray(self.u_proj, dtype=np.float64)
        if u.shape != image.shape:
            raise ShapeError(f"u_proj: expected the image's shape {image.shape}, got {u.shape}")
        object.__setattr__(self, "image", image.astype(np.float32))
        object.__setattr__(self, "u_proj", u)
        if self.distance_mm is not None:
            object.__setattr__(self, "distance_mm", _num(self.distance_mm, "distance_mm", 0.0))

    @classmethod
    def self_reference(cls, params: SpeckleParams) -> SpeckleReference:
        """The projector's own pattern, with ``u_proj`` its column (the projector as its own camera)."""
        pattern = speckle_pattern(params.projector_size, params.dot_fraction, params.dot_size_px, params.pattern_seed)
        h, w = pattern.shape
        return cls(pattern, np.broadcast_to(np.arange(w, dtype=np.float64), (h, w)).copy())

    @classmethod
    def from_plane(cls, image: np.ndarray, rig: RigModel, plane: Plane, camera_index: int = 0) -> SpeckleReference:
        """A reference-plane capture: ``u_proj`` from the rig's geometry.

        Parameters
        ----------
        image : (H, W) or (H, W, 3) array
            The camera's capture of the pattern on the plane (DN).
        rig : RigModel
            The calibrated rig.
        plane : Plane
            The reference plane in the camera's frame (mm).
        camera_index : int
            The camera that took ``image``.

        Raises
        ------
        ShapeError
            For an image that is not of the camera's size.
        InputError
            For a bad camera index or plane.
        """
        if not isinstance(rig, RigModel):
            raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
        if not isinstance(plane, Plane):
            raise InputError(f"plane: expected a Plane, got {type(plane).__name__}")
        img = np.asarray(image)
        rig.check_capture_size(camera_index, img.shape[0], img.shape[1])
        camera = rig.cameras[camera_index]
        points = ray_plane_points(camera.pixel_rays(), plane)
        uv = rig.projector.project(rig.proj_from_cam(camera_index).apply(points.reshape(-1, 3)))
        u = uv[:, 0].reshape(img.shape[:2])
        inside = (u >= -0.5) & (u <= rig.projector.size.width - 0.5)
        distance = abs(plane.offset_mm) if abs(plane.normal[2]) > 0.999 else None
        return cls(img, np.where(inside, u, np.nan), distance)

    @classmethod
    def from_rig(
        cls, pattern: np.ndarray, rig: RigModel, plane: Plane, camera_index: int = 0, *, blur_sigma_px: float = 0.0
    ) -> SpeckleReference:
        """A predicted reference: the projector's pattern as the calibrated camera would see it on ``plane``.

        Each camera pixel's ray meets the plane; the pattern is sampled (bilinear) at the
        projector pixel of that point. No capture is needed, only the calibration; the
        prediction lacks the real optics' blur and the surface's shading, which the ZNCC
        match tolerates (``blur_sigma_px`` blurs it like the camera, if known).

        Parameters
        ----------
        pattern : (Hp, Wp) array
            The projected frame (``codec.generate()[0]``).
        rig : RigModel
        plane : Plane
            In the camera's frame (mm).
        camera_index : int
        blur_sigma_px : float
            Gaussian blur of the prediction (camera px; 0 = none).

        Raises
        ------
        ShapeError
            For a pattern not of the projector's size.
        InputError
            For a bad rig, plane or blur.
        """
        if not isinstance(rig, RigModel):
            raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
        if not isinstance(plane, Plane):
            raise InputError(f"plane: expected a Plane, got {type(plane).__name__}")
        pat = np.asarray(pattern, dtype=np.float32)
        if pat.shape != rig.projector.size.shape:
            raise ShapeError(f"pattern: expected the projector's shape {rig.projector.size.shape}, got {pat.shape}")
        sigma = _num(blur_sigma_px, "blur_sigma_px", 0.0)
        camera = rig.cameras[camera_index]
        points = ray_plane_points(camera.pixel_rays(), plane)
        uv = rig.projector.project(rig.proj_from_cam(camera_index).apply(points.reshape(-1, 3)))
        h, w = camera.size.shape
        map_u = np.nan_to_num(uv[:, 0].reshape(h, w), nan=-1e6).astype(np.float32)
        map_v = np.nan_to_num(uv[:, 1].reshape(h, w), nan=-1e6).astype(np.float32)
        image = cv2.remap(pat, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        if sigma > 0:
            image = cv2.GaussianBlur(image, (0, 0), sigma)
        u = uv[:, 0].reshape(h, w)
        inside = (u >= -0.5) & (u <= rig.projector.size.width - 0.5)
        distance = abs(plane.offset_mm) if abs(plane.normal[2]) > 0.999 else None
        return cls(image, np.where(inside, u, np.nan), distance)


def reference_plane_depth(
    disparity_px: Any, reference_distance_mm: float, focal_px: float, baseline_mm: float
) -> np.ndarray:
    """Depth from the disparity against a reference plane: ``Z = Z0 / (1 + Z0 d / (f b))`` (mm).

    For a rectified, fronto-parallel camera-projector pair with baseline ``b`` (mm) and the
    camera's focal length ``f`` (px), ``d`` is the shift (px) of a point's dots against the
    reference, positive for points closer than the reference (Kinect's convention). With the
    projector at ``+b`` along the camera's x axis that is **minus** the disparity of
    :func:`match_rows` (a farther point's block is found to the right in the reference).

    Raises
    ------
    InputError
        For a non-positive distance, focal length or baseline.
    """
    z0 = _num(reference_distance_mm, "reference_distance_mm", 0.0)
    f = _num(focal_px, "focal_px", 0.0)
    b = _num(baseline_mm, "baseline_mm", 0.0)
    if min(z0, f, b) <= 0:
        raise InputError(f"reference_distance_mm, focal_px, baseline_mm: expected numbers > 0, got {z0}, {f}, {b}")
    d = np.asarray(disparity_px, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = z0 / (1.0 + z0 * d / (f * b))
    return np.where(z > 0, z, np.nan)


def _box_mean(x: np.ndarray, block: int) -> np.ndarray:
    return cv2.boxFilter(x, cv2.CV_32F, (block, block), normalize=True, borderType=cv2.BORDER_REFLECT)


def match_rows(
    image: np.ndarray, reference: np.ndarray, block: int, d_min: int, d_max: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ZNCC block matching along rows: the block at ``(x, y)`` of ``image`` against ``(x + d, y)`` of ``reference``.

    Parameters
    ----------
    image, reference : (H, W) arrays
        Grey images (they may differ in width; rows must match).
    block : int
        Odd block side (px).
    d_min, d_max : int
        Disparity search range (px).

    Returns
    -------
    disparity : (H, W) float64
        Sub-pixel disparity (parabola through the scores around the best integer one); NaN without a match.
    score : (H, W) float32
        ZNCC of the best integer disparity (NaN without a match).
    block_std : (H, W) float32
        Standard deviation of the image's block (DN).
    at_edge : (H, W) bool
        The best disparity is an end of the search range (no refinement, not trusted).

    Raises
    ------
    ShapeError
        If the images have different heights or are not 2-D.
    """
    a = np.asarray(image, dtype=np.float32)
    r = np.asarray(reference, dtype=np.float32)
    if a.ndim != 2 or r.ndim != 2 or a.shape[0] != r.shape[0]:
        raise ShapeError(
            f"image, reference: expected 2-D images with the same number of rows, got {a.shape}, {r.shape}"
        )
    h, w = a.shape
    wr = r.shape[1]
    mean_a = _box_mean(a, block)
    var_a = np.maximum(_box_mean(a * a, block) - mean_a * mean_a, 0.0)
    mean_r = _box_mean(r, block)
    var_r = np.maximum(_box_mean(r * r, block) - mean_r * mean_r, 0.0)
    n_d = d_max - d_min + 1
    margin = block // 2
    scores = np.full((n_d, h, w), np.nan, dtype=np.float32)
    cols = np.arange(w)
    for i, d in enumerate(range(d_min, d_max + 1)):
        src = cols + d
        ok = (src >= 0) & (src < wr)
        if not ok.any():
            continue
        shifted = np.zeros((h, w), np.float32)
        shifted[:, ok] = r[:, src[ok]]
        # the reference's own block statistics at x + d (its box filter was taken on the reference itself)
        mr = np.zeros((h, w), np.float32)
        vr = np.zeros((h, w), np.float32)
        mr[:, ok] = mean_r[:, src[ok]]
        vr[:, ok] = var_r[:, src[ok]]
        cross = _box_mean(a * shifted, block) - mean_a * mr
        with np.errstate(divide="ignore", invalid="ignore"):
            s = cross / np.sqrt(var_a * vr)
        # only blocks wholly inside both images are matched
        inside = (src - margin >= 0) & (src + margin < wr) & (cols - margin >= 0) & (cols + margin < w)
        s[:, ~inside] = np.nan
        scores[i] = s
    filled = np.where(np.isfinite(scores), scores, -np.inf)
    best = np.argmax(filled, axis=0)
    score = np.take_along_axis(filled, best[None], axis=0)[0]
    found = np.isfinite(score)
    score = np.where(found, score, np.nan)
    at_edge = (best == 0) | (best == n_d - 1)
    lo = np.take_along_axis(filled, np.clip(best - 1, 0, n_d - 1)[None], axis=0)[0]
    hi = np.take_along_axis(filled, np.clip(best + 1, 0, n_d - 1)[None], axis=0)[0]
    denom = lo - 2.0 * score + hi
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(np.isfinite(denom) & (denom < 0), 0.5 * (lo - hi) / denom, 0.0)
    delta = np.where(at_edge, 0.0, np.clip(delta, -0.5, 0.5))
    disparity = np.where(found, d_min + best + delta, np.nan)
    return disparity, np.where(found, score, np.nan).astype(np.float32), np.sqrt(var_a), at_edge


class SpeckleCodec(Codec):
    """One random dot frame, decoded by block matching along rows against a reference (see the module)."""

    NAME = "speckle"
    PARAMS = SpeckleParams

    def __init__(self, params: SpeckleParams, reference: SpeckleReference | None = None) -> None:
        if not isinstance(params, SpeckleParams):
            raise InputError(f"params: expected SpeckleParams, got {type(params).__name__}")
        if reference is not None and not isinstance(reference, SpeckleReference):
            raise InputError(f"reference: expected a SpeckleReference or None, got {type(reference).__name__}")
        self._params = params
        self._reference = reference

    @property
    def name(self) -> str:
        return self.NAME

    @property
    def params(self) -> SpeckleParams:
        return self._params

    @property
    def reference(self) -> SpeckleReference:
        """The reference decode matches against (the self-reference unless one was given)."""
        return self._reference if self._reference is not None else SpeckleReference.self_reference(self._params)

    def frame_labels(self) -> tuple[str, ...]:
        return ("speckle",)

    @property
    def white_index(self) -> None:
        return None

    @property
    def black_index(self) -> None:
        return None

    def _layout_summary(self) -> str:
        p = self._params
        return f"random speckle, {p.dot_fraction:g} of {p.dot_size_px} px dots (pattern {p.pattern_seed}), one frame"

    def _sequence_problems(self, sample: np.ndarray, dtype: np.dtype) -> list[str]:
        """No reference frames: the one frame must vary (dots and gaps), not be one flat level."""
        x = sample[0]
        if x.size == 0 or float(x.max() - x.min()) < MIN_SPREAD_DN:
            return [f"frame 0 ('speckle') is flat (spread below {MIN_SPREAD_DN:g} DN: no dots seen)"]
        return []

    def generate(self) -> np.ndarray:
        """``(1, Hp, Wp)`` uint8: the dot pattern."""
        p = self._params
        return speckle_pattern(p.projector_size, p.dot_fraction, p.dot_size_px, p.pattern_seed)[None]

    def decode(
        self, captures: np.ndarray, *, check: bool = True, reference: SpeckleReference | None = None
    ) -> Correspondence:
        """Match the capture against the reference along rows.

        Parameters
        ----------
        captures : (1, H, W) or (1, H, W, 3) array
            The speckle capture (DN).
        check : bool
            Run :meth:`check_sequence` first.
        reference : SpeckleReference, optional
            Overrides the codec's reference for this call (same number of rows as the capture).

        Returns
        -------
        Correspondence
            ``u_proj`` (px), ``valid``, ``contrast`` (block standard deviation, DN).

        Raises
        ------
        ShapeError, InputError
            For captures :meth:`check_captures` refuses, or a reference of another height.
        SequenceError
            With ``check=True``, for a flat frame.
        """
        stack = self.check_captures(captures)
        if check:
            self._check_stack(stack)
        if reference is not None and not isinstance(reference, SpeckleReference):
            raise InputError(f"reference: expected a SpeckleReference or None, got {type(reference).__name__}")
        ref = reference if reference is not None else self.reference
        image = stack[0]
        if ref.image.shape[0] != image.shape[0]:
            hint = (
                " (the self-reference is the projector's own pattern and fits captures of the projector's size only; "
                "give a reference-plane capture, SpeckleReference.from_plane, or a prediction, SpeckleReference.from_rig)"
                if ref is not reference and self._reference is None
                else ""
            )
            raise ShapeError(
                f"reference: expected {image.shape[0]} rows (the capture's), got {ref.image.shape[0]} "
                f"(shape {ref.image.shape}){hint}"
            )
        p = self._params
        disparity, score, block_std, at_edge = match_rows(
            image, ref.image, p.block_size_px, p.min_disparity_px, p.max_disparity_px
        )
        valid = np.isfinite(disparity) & (score >= p.min_score) & ~at_edge & (block_std >= p.min_block_std_dn)
        h, w = image.shape
        x = np.arange(w)[None, :] + np.where(valid, disparity, 0.0)
        x0 = np.clip(np.floor(x).astype(np.int64), 0, ref.image.shape[1] - 1)
        x1 = np.clip(x0 + 1, 0, ref.image.shape[1] - 1)
        frac = x - x0
        rows = np.arange(h)[:, None]
        u = (1.0 - frac) * ref.u_proj[rows, x0] + frac * ref.u_proj[rows, x1]
        u = np.where(frac == 0.0, ref.u_proj[rows, x0], u)
        valid &= np.isfinite(u)
        return Correspondence(
            u_proj=np.where(valid, u, np.nan),
            v_proj=None,
            valid=valid,
            projector_size=p.projector_size,
            contrast=block_std.astype(np.float32),
        )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SpeckleCodec:
        """Inverse of :meth:`to_dict` (the ``"name"`` key is optional); the codec gets the self-reference.

        Raises
        ------
        InputError
            For another codec's name, unknown keys or invalid values.
        """
        if not isinstance(data, dict):
            raise InputError(f"data: expected a mapping, got {type(data).__name__}")
        values = dict(data)
        name = values.pop("name", cls.NAME)
        if name != cls.NAME:
            raise InputError(f"name: expected {cls.NAME!r}, got {name!r}")
        return cls(SpeckleParams.from_dict(values))


def build_speckle_codec(
    projector_size: ImageSize, reference: SpeckleReference | None = None, **params: Any
) -> SpeckleCodec:
    """Registry builder: :class:`SpeckleParams` keywords plus an optional ``reference``.

    Raises
    ------
    InputError
        For unknown or invalid parameters.
    """
    from dataclasses import fields

    allowed = [f.name for f in fields(SpeckleParams) if f.name != "projector_size"]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise InputError(f"speckle codec: unknown parameters {unknown}; expected some of {allowed} or 'reference'")
    return SpeckleCodec(SpeckleParams(projector_size=projector_size, **params), reference)
