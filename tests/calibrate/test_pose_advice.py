"""Pose advice on the virtual rig: the advised poses against random ones, and ``--advise`` on the command line.

The trials use synthetic detections (true pixels plus Gaussian noise, no rendering). In each,
a calibration from 5 random poses gets 3 more poses — the 3 advised from 40 candidates, or 3
of the same candidates at random — and is *recalibrated* with them (new synthetic
observations); the worst-case length uncertainty over the volume of the first 5 boards is
then read from each recalibration's own covariance, not from the prediction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from lightscan._core.boards import Board
from lightscan._core.errors import InputError
from lightscan.calibrate import trust
from lightscan.calibrate.projector import calibrate_projector_camera
from lightscan.cli import calibrate_cmd
from lightscan.sim.board import random_board_poses
from lightscan.sim.default_rig import scaled_rig_model

RIG = scaled_rig_model(0.25)
BOARD = Board("checkerboard", 9, 7, 12.0)
NOISE_PX = 0.1
N_TRIALS = 20
N_START, N_ADD, N_CANDIDATES = 5, 3, 40
#: The advice must beat random poses in at least this fraction of the trials ...
MIN_WIN_FRACTION = 0.8
#: ... and lower the worst-case uncertainty by a clear margin on the median trial (advised / random).
MAX_MEDIAN_RATIO = 0.8
#: The information-matrix prediction against the recalibration (median relative difference): the
#: recalibration sees new noise and re-estimates the residual variance.
MAX_PREDICTION_ERROR = 0.1


def _calibrate(views):
    return calibrate_projector_camera(views, RIG.cameras[0].size, RIG.projector.size, outlier_factor=None)


def _worst_um(cal, box) -> float:
    p, q = trust.box_lengths(*box)
    return 1000.0 * float(np.max(trust.RigUncertainty(cal).length_std_mm(p, q)))


@pytest.mark.slow
def test_advised_poses_beat_random_poses() -> None:
    gen = np.random.default_rng(11)
    rows = []
    for _ in range(N_TRIALS):
        start = trust.synthetic_board_views(
            RIG, BOARD, random_board_poses(RIG, BOARD, N_START, rng=gen), noise_px=NOISE_PX, rng=gen
        )
        cal = _calibrate(start)
        box = trust.board_volume(cal, start)
        half = N_CANDIDATES // 2
        cands = random_board_poses(RIG, BOARD, half, rng=gen)
        cands += random_board_poses(RIG, BOARD, N_CANDIDATES - half, max_tilt_deg=50.0, rng=gen)
        # the virtual rig's world frame is its camera's: candidates are cam_from_board
        advice = trust.advise_poses(cal, BOARD, box=box, candidates=cands, n_advice=N_ADD)
        random_pick = [cands[i] for i in gen.choice(len(cands), N_ADD, replace=False)]
        after = []
        for extra in ([a.cam_from_board for a in advice.advised], random_pick):
            added = trust.synthetic_board_views(RIG, BOARD, extra, noise_px=NOISE_PX, rng=gen, prefix="added")
            after.append(_worst_um(_calibrate(start + added), box))
        rows.append((_worst_um(cal, box), advice.advised[-1].predicted_worst_length_std_um, *after))
    r = np.array(rows)
    wins = float(np.mean(r[:, 2] < r[:, 3]))
    ratio = float(np.median(r[:, 2] / r[:, 3]))
    prediction = float(np.median(np.abs(r[:, 1] / r[:, 2] - 1)))
    print(
        f"{N_TRIALS} trials, worst-case length std (µm) median: start {np.median(r[:, 0]):.0f}, "
        f"+3 advised {np.median(r[:, 2]):.0f} (predicted {np.median(r[:, 1]):.0f}), +3 random {np.median(r[:, 3]):.0f}; "
        f"advised better in {wins:.0%}, median ratio {ratio:.2f}, median prediction error {prediction:.1%}"
    )
    assert wins >= MIN_WIN_FRACTION
    assert ratio <= MAX_MEDIAN_RATIO
    assert prediction <= MAX_PREDICTION_ERROR
    assert np.all(r[:, 2] < r[:, 0])  # adding the advised poses always helps


def test_advice_describes_the_poses() -> None:
    gen = np.random.default_rng(4)
    views = trust.synthetic_board_views(
        RIG, BOARD, random_board_poses(RIG, BOARD, N_START, rng=gen), noise_px=NOISE_PX, rng=gen
    )
    cal = _calibrate(views)
    advice = trust.advise_poses(cal, BOARD, box=trust.board_volume(cal, views), n_candidates=12, rng=1)
    assert len(advice.advised) == 3 and advice.n_candidates <= 12
    scores = [a.predicted_worst_length_std_um for a in advice.advised]
    assert scores == sorted(scores, reverse=True) and scores[0] < advice.current_worst_length_std_um
    for a in advice.advised:
        text = a.describe()
        assert "tilt" in text and "distance" in text and "camera image" in text and "projector image" in text
        assert 0 <= a.tilt_deg <= 90 and a.distance_mm > 0
    with pytest.raises(InputError, match="n_advice"):
        trust.advise_poses(cal, BOARD, box=trust.board_volume(cal, views), n_advice=0)


def test_cli_advise_prints_three_poses(tmp_path: Path) -> None:
    app = typer.Typer()
    calibrate_cmd.register(app)

    @app.command()
    def other() -> None:  # keeps "calibrate" a sub-command group
        pass

    out = tmp_path / "virtual"
    res = CliRunner().invoke(
        app, ["calibrate", "virtual", "--out", str(out), "--scale", "0.25", "--views", "5", "--advise"]
    )
    assert res.exit_code == 0, res.output
    assert "board poses to add" in res.output and "3-D self-check" in res.output
    assert res.output.count("tilt ") == 3
    assert (out / "trust.json").is_file()
