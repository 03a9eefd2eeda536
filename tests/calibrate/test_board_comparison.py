"""Checkerboard corners vs circle-grid centres under projected fringes, against the virtual rig's truth.

The claim tested: "chessboard corners under fringes are read badly, circle centres are better".
On the virtual rig (640x512 camera, 640x400 projector, 8 poses, the same noise for both boards)
the measured figures (``compare_boards(n_views=8, rng=0)``) are, RMS / p95 in px:

=====  ==============================  ===============  ===============
codec  features                        camera           projector
=====  ==============================  ===============  ===============
phase  checkerboard corners            0.0213 / 0.0344  0.0210 / 0.0354
phase  circles read as corners         0.0242 / 0.0365  0.0264 / 0.0445
phase  circles, ring fit               0.0242 / 0.0365  0.0211 / 0.0334
phase  circles, ring fit, corrected    0.0144 / 0.0252  0.0147 / 0.0244
gray   checkerboard corners            0.0297 / 0.0505  0.0414 / 0.0782
gray   circles read as corners         0.0254 / 0.0391  0.0412 / 0.0741
gray   circles, ring fit               0.0254 / 0.0391  0.0362 / 0.0656
gray   circles, ring fit, corrected    0.0166 / 0.0289  0.0335 / 0.0636
=====  ==============================  ===============  ===============

So the corners are not read badly here (a few hundredths of a pixel), and circle centres are
better (projector 0.70x with the phase code, 0.81x with the Gray code; camera 0.68x / 0.56x)
only when they are read as circles: over the bright ring and with the perspective bias removed.
Read like corners they are worse (phase) or no better (Gray).
"""

from __future__ import annotations

import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import InputError
from lightscan.calibrate.workflow import COMPARISON_CODECS, compare_boards

N_VIEWS = 8
#: Circle centres (ring fit, corrected) against corners, projector side: measured 0.70 (phase) and 0.81
#: (Gray, where the stripe quantization w / sqrt(12) sets a floor common to both boards); require < 0.9.
MAX_PROJECTOR_RATIO = 0.9
#: Camera side: measured 0.68 and 0.56 (blob centroids average more pixels than a saddle fit); require < 0.8.
MAX_CAMERA_RATIO = 0.8
#: Circle centres read as corners (dark disc in the fit): measured 1.26 (phase) and 1.00 (Gray) of the
#: corners' error: not better than corners, within 5 %.
MIN_AS_CORNERS_RATIO = 0.95
# Requirements on every calibration of the comparison (as for the checkerboard's calibration).
MAX_FOCAL_REL_ERROR = 1e-3
MAX_PRINCIPAL_POINT_ERROR_PX = 1.0


@pytest.fixture(scope="module")
def comparison():
    return compare_boards(n_views=N_VIEWS, rng=0)


def _print(cmp) -> None:
    for r in cmp.rows:
        print(
            f"{r.codec:5s} {r.method:18s} camera {r.camera_feature_rms_px:.4f} / {r.camera_feature_p95_px:.4f}  "
            f"projector {r.projector_feature_rms_px:.4f} / {r.projector_feature_p95_px:.4f}  "
            f"reproj {r.camera_rms_px:.4f} / {r.projector_rms_px:.4f}  "
            f"focal {r.camera_focal_rel_error:.2e} / {r.projector_focal_rel_error:.2e}  "
            f"pp {r.camera_principal_error_px:.3f} / {r.projector_principal_error_px:.3f}"
        )


@pytest.mark.slow
@pytest.mark.parametrize("codec", COMPARISON_CODECS)
def test_circle_centres_beat_corners_only_when_read_as_circles(comparison, codec: str) -> None:
    _print(comparison)
    assert comparison.n_views == N_VIEWS
    corners = comparison.row(codec, "corners")
    as_corners = comparison.row(codec, "circles_as_corners")
    ring = comparison.row(codec, "circles")
    corrected = comparison.row(codec, "circles_corrected")
    # the claim holds for properly read circles: projector side (RMS and p95) and camera side
    assert corrected.projector_feature_rms_px < MAX_PROJECTOR_RATIO * corners.projector_feature_rms_px
    assert corrected.projector_feature_p95_px < MAX_PROJECTOR_RATIO * corners.projector_feature_p95_px
    assert corrected.camera_feature_rms_px < MAX_CAMERA_RATIO * corners.camera_feature_rms_px
    # ... and not for circle centres read like corners
    assert as_corners.projector_feature_rms_px > MIN_AS_CORNERS_RATIO * corners.projector_feature_rms_px
    # each step of reading circles as circles helps: the ring fit, then the bias correction
    assert ring.projector_feature_rms_px < as_corners.projector_feature_rms_px
    assert corrected.projector_feature_rms_px < ring.projector_feature_rms_px
    assert corrected.camera_feature_rms_px < ring.camera_feature_rms_px


@pytest.mark.slow
def test_every_calibration_of_the_comparison_meets_the_requirements(comparison) -> None:
    for r in comparison.rows:
        assert r.camera_focal_rel_error < MAX_FOCAL_REL_ERROR and r.projector_focal_rel_error < MAX_FOCAL_REL_ERROR
        assert r.camera_principal_error_px < MAX_PRINCIPAL_POINT_ERROR_PX
        assert r.projector_principal_error_px < MAX_PRINCIPAL_POINT_ERROR_PX
    data = comparison.to_dict()
    assert data["version"] == 1 and len(data["rows"]) == 4 * len(COMPARISON_CODECS)


def test_compare_boards_checks_its_boards() -> None:
    with pytest.raises(InputError, match="checkerboard"):
        compare_boards(checkerboard=Board("circles", 9, 7, 12.0))
    with pytest.raises(InputError, match="circle grid"):
        compare_boards(circles=Board("checkerboard", 9, 7, 12.0))
    with pytest.raises(InputError, match="fit inside"):
        compare_boards(circles=Board("circles", 12, 9, 12.0))
    with pytest.raises(InputError, match="codecs"):
        compare_boards(codecs=("binary",))


@pytest.mark.slow
def test_cli_compare_boards() -> None:
    import typer
    from typer.testing import CliRunner

    from lightscan.cli import calibrate_cmd

    app = typer.Typer()
    calibrate_cmd.register(app)

    @app.command()
    def other() -> None:  # a second command keeps "calibrate" a sub-command group
        pass

    res = CliRunner().invoke(app, ["calibrate", "virtual", "--compare-boards", "--views", "4"])
    assert res.exit_code == 0, res.output
    for text in ("feature errors against the truth", "corners", "circles, ring+corr.", "phase", "gray"):
        assert text in res.output
