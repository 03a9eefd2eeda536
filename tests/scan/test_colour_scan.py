"""Acceptance: a coloured, textured scene scanned through the CLI with an RGB camera.

The ``textured`` scene (colour patches on the sphere and the back plane) is scanned twice
with ``lightscan scan`` on the quarter-scale virtual rig (320x256 camera), once with the
RGB camera (``--colour``) and once with the default mono camera, same noise seed. The
colour scan's PLY must carry each point's colour as the camera's white frame sees it,
and its geometry must be that of the grey scan.

Colour tolerance, ``COLOUR_ERROR_TOL = 3 %`` of full scale (255 DN), as a mean over the
points and the three channels of ``|PLY colour - expected|``, where the expected colour
is the true albedo through the camera's white-balanced channel response times what an
albedo-1 surface returns in the white frame there (``Renderer.camera_albedo`` times
``Renderer.white_reference_dn``: projector white and ambient light, Lambert shading):

- noise: a patch channel sits at S = 30..175 DN; shot noise ``S / (10000 e- / 255 DN)``
  plus read noise 0.5 DN gives sigma = 0.95..2.2 DN, so a mean absolute error of
  ``sqrt(2 / pi) sigma`` <= 1.7 DN = 0.7 % of full scale;
- quantization: rounding to integer DN adds ``1 / sqrt(12)`` = 0.29 DN rms (inside the
  figure above, which already includes it: sigma^2 + 1/12);
- blur at texture edges: the camera's defocus (Gaussian, sigma 0.5 px) mixes the colours
  of neighbouring patches within ~3 sigma = 1.5 px, and the pixel footprint adds up to one
  more pixel; every pixel within ``EDGE_EXCLUSION_PX = 3`` px of a change of true albedo
  or of the object seen (the sphere's outline) is excluded, leaving the patch interiors,
  where the white frame is the uniform field the prediction assumes.

The expected mean error is therefore below ~0.8 %; the 3 % bound keeps a factor ~4 for
the sub-pixel position of the decoded point against the pixel the colour is taken from
(the colour is the pixel's, as is the truth it is compared with). The geometry must
agree within ``GEOMETRY_RMS_REL_TOL = 5 %``: both scans decode the same Gray code from
grey levels (the colour capture through ``rgb_to_grey``), so the RMS error, dominated by
the one-projector-pixel quantization of the code, only moves with the few pixels whose
classification the different noise flips.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from typer.testing import CliRunner

from lightscan.cli.main import app
from lightscan.cloud.io import read_ply
from lightscan.sim import CameraColour, RenderSettings, make_virtual_rig, scaled_rig_model

RIG_SCALE = 0.25
COLOUR_ERROR_TOL = 0.03  # fraction of full scale, mean over points and channels
GEOMETRY_RMS_REL_TOL = 0.05
EDGE_EXCLUSION_PX = 3
FULL_SCALE_DN = 255.0

runner = CliRunner()


def _scan(out: Path, *extra: str) -> dict:
    args = ["scan", "--scene", "textured", "--rig-scale", str(RIG_SCALE), "--seed", "1", "--out", str(out), *extra]
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads((out / "manifest.json").read_text())


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> tuple[Path, dict, Path, dict]:
    root = tmp_path_factory.mktemp("colour_scan")
    colour, grey = root / "colour", root / "grey"
    return colour, _scan(colour, "--colour"), grey, _scan(grey)


def _away_from_edges(truth) -> np.ndarray:
    """Pixels farther than EDGE_EXCLUSION_PX from a change of true albedo or of the object seen."""
    albedo = np.nan_to_num(truth.albedo_rgb, nan=-1.0)
    index = truth.object_index
    edge = np.zeros(index.shape, dtype=bool)
    for axis in (0, 1):
        change = np.any(np.diff(albedo, axis=axis) != 0, axis=-1) | (np.diff(index, axis=axis) != 0)
        if axis == 0:
            edge[1:] |= change
            edge[:-1] |= change
        else:
            edge[:, 1:] |= change
            edge[:, :-1] |= change
    return ~ndimage.binary_dilation(edge, iterations=EDGE_EXCLUSION_PX)


def test_colour_scan_writes_rgb_captures_and_a_coloured_cloud(scans) -> None:
    colour, manifest, grey, grey_manifest = scans
    assert manifest["cameras"][0]["channels"] == 3
    assert grey_manifest["cameras"][0]["channels"] == 1
    cloud = read_ply(colour / "cloud.ply")
    assert cloud.colors is not None and cloud.count == manifest["stats"]["valid_pixels"]
    # a colour chart: the points are far from grey
    spread = cloud.colors.astype(float).max(axis=1) - cloud.colors.astype(float).min(axis=1)
    assert np.median(spread) > 40
    grey_cloud = read_ply(grey / "cloud.ply")
    assert grey_cloud.colors is not None
    assert np.all(grey_cloud.colors == grey_cloud.colors[:, :1])
    import open3d as o3d

    assert len(o3d.io.read_point_cloud(str(colour / "cloud.ply")).colors) == cloud.count


def test_point_colours_match_the_true_albedo_in_the_white_balance(scans) -> None:
    colour, _, _, _ = scans
    rig = make_virtual_rig(
        "textured", model=scaled_rig_model(RIG_SCALE), settings=RenderSettings(colour=CameraColour()), rng=1
    )
    renderer = rig.renderers[0]
    truth = renderer.truth
    expected_dn = renderer.white_reference_dn()[..., None] * renderer.camera_albedo()
    valid = np.load(colour / "cam0" / "pointmap.npz")["valid"]
    colours = read_ply(colour / "cloud.ply").colors
    assert colours is not None and colours.shape[0] == valid.sum()
    keep = _away_from_edges(truth)[valid] & truth.lit[valid]
    assert keep.sum() > 0.5 * valid.sum()
    error = np.abs(colours[keep].astype(float) - expected_dn[valid][keep]) / FULL_SCALE_DN
    mean_error = float(error.mean())
    print(f"colour error: mean {100 * mean_error:.2f} % of full scale over {int(keep.sum())} points")
    assert mean_error < COLOUR_ERROR_TOL
    # no channel is biased: the white balance is the camera's
    assert np.all(np.abs((colours[keep] - expected_dn[valid][keep]).mean(axis=0)) < 0.01 * FULL_SCALE_DN)


def test_colour_scan_geometry_equals_the_grey_scan(scans) -> None:
    _, manifest, _, grey_manifest = scans
    rms_colour = manifest["stats"]["truth_rms_error_mm"]
    rms_grey = grey_manifest["stats"]["truth_rms_error_mm"]
    print(f"truth RMS: colour {rms_colour:.4f} mm, grey {rms_grey:.4f} mm")
    assert abs(rms_colour - rms_grey) <= GEOMETRY_RMS_REL_TOL * rms_grey


def test_reconstruct_keeps_colour_frames_when_asked(scans, tmp_path) -> None:
    """A folder of RGB frames reconstructs with the same colours (``--colour``) or in grey (default)."""
    colour, manifest, _, _ = scans
    captures, rig = colour / "cam0" / "captures", colour / "rig.json"
    out_colour, out_grey = tmp_path / "colour", tmp_path / "grey"
    for out, extra in ((out_colour, ["--colour"]), (out_grey, [])):
        args = ["reconstruct", str(captures), "--calibration", str(rig), "--out", str(out), *extra]
        result = runner.invoke(app, args, catch_exceptions=False)
        assert result.exit_code == 0, result.output
    original = read_ply(colour / "cloud.ply").colors
    again = read_ply(out_colour / "cloud.ply").colors
    assert original is not None and again is not None
    np.testing.assert_array_equal(again, original)
    assert json.loads((out_colour / "manifest.json").read_text())["cameras"][0]["channels"] == 3
    grey = read_ply(out_grey / "cloud.ply").colors
    assert grey is not None and np.all(grey == grey[:, :1])
    assert (
        json.loads((out_grey / "manifest.json").read_text())["stats"]["valid_pixels"]
        == manifest["stats"]["valid_pixels"]
    )
