"""Sequence sanity checks: each codec refuses frames that do not behave as its own, naming them.

Virtual captures of the Gray, robust and phase-shift families pass; swapped references, shuffled inverse pairs,
non-binary bit frames and flat fringes are refused; SLStudio's calibration frames (a phase-shift
sequence) are refused as a Gray-code scan of the same frame count, by the library and by
``lightscan reconstruct``; SLStudio's real Gray-code skull scan passes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lightscan._core.errors import InputError, SequenceError
from lightscan._core.images import read_image_stack
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.cli.main import app
from lightscan.patterns import CODEC_FAMILIES, codec_from_name
from lightscan.patterns._sanity import MIN_CHECKED_PIXELS
from lightscan.patterns.registry import slstudio_calibration_params, slstudio_gray_params
from lightscan.sim import Renderer, make_scene, scaled_rig_model

SEED = 31337
#: The codec families checked here: the Gray family, the codes robust to global light and the phase-shift family
#: (the other families' own tests check their rules).
FAMILIES = (
    "gray",
    "binary",
    "xor02",
    "xor04",
    "maxminsw",
    "ensemble",
    "phase",
    "phase_cue",
    "heterodyne",
    "gray_phase",
)
#: Parameters of the virtual scans (a 320 x 200 projector; fringe pitch 16 px); other families use their defaults.
PARAMS: dict[str, dict] = {
    "phase": dict(n_steps=4, pitch_px=16),
    "phase_cue": dict(n_steps=4, n_periods=20),
    "heterodyne": dict(n_steps=4, pitch_px=16),
    "gray_phase": dict(n_steps=4, pitch_px=16),
}


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(make_scene("sphere"), scaled_rig_model(0.25))


def _scan(renderer: Renderer, name: str, **extra) -> tuple:
    codec = codec_from_name(name, renderer.projector_size, **{**PARAMS.get(name, {}), **extra})
    rng = np.random.default_rng(SEED)
    return codec, np.stack([renderer.render(f, rng) for f in codec.generate()])


def test_families_are_registered() -> None:
    assert set(PARAMS) <= set(FAMILIES) <= set(CODEC_FAMILIES)


@pytest.mark.parametrize("name", FAMILIES)
def test_virtual_scans_pass(renderer: Renderer, name: str) -> None:
    codec, stack = _scan(renderer, name)
    codec.check_sequence(stack)
    assert codec.decode(stack).valid.any()


@pytest.mark.parametrize("name", ["gray", "xor04", "ensemble", "phase_cue"])
def test_swapped_references_are_refused(renderer: Renderer, name: str) -> None:
    extra = {"references": True} if name == "phase_cue" else {}
    codec, stack = _scan(renderer, name, **extra)
    w, b = codec.white_index, codec.black_index
    stack[[w, b]] = stack[[b, w]]
    with pytest.raises(SequenceError) as exc:
        codec.decode(stack)
    message = str(exc.value)
    assert f"frame {w} ('white') is darker than frame {b} ('black')" in message, message
    assert "\n" not in message
    codec.decode(stack, check=False)  # experts may skip the check


@pytest.mark.parametrize("name", ["gray", "xor02", "maxminsw"])
def test_shuffled_inverse_pairs_are_refused(renderer: Renderer, name: str) -> None:
    codec, stack = _scan(renderer, name)
    labels = codec.frame_labels()
    inverse_of_first = labels.index(f"{labels[0]} inverse")
    assert inverse_of_first == 1 and labels[3] == f"{labels[2]} inverse"
    stack[[1, 3]] = stack[[3, 1]]  # the first two bit frames swap inverses
    with pytest.raises(SequenceError, match=r"frames 0 \('u bit \d+'\), 2 \('u bit \d+'\) and their inverses do not"):
        codec.decode(stack)


def test_grey_bit_frames_are_refused(renderer: Renderer) -> None:
    codec, stack = _scan(renderer, "gray", inverse=False)
    w, b = codec.white_index, codec.black_index
    stack[0] = ((stack[w].astype(np.float32) + stack[b]) / 2).astype(stack.dtype)  # the MSB frame at mid grey
    with pytest.raises(SequenceError, match=r"frame 0 \('u bit 8'\) is not two-level"):
        codec.decode(stack)


def test_flat_fringes_are_refused(renderer: Renderer) -> None:
    codec, stack = _scan(renderer, "phase")
    flat = stack[:4].mean(axis=0).astype(stack.dtype)
    stack[:4] = flat
    with pytest.raises(SequenceError, match=r"frames 0 \('u step 0'\), 1 \('u step 1'\).* not modulated fringes"):
        codec.decode(stack)


def test_sequence_error_is_an_input_error() -> None:
    assert issubclass(SequenceError, InputError) and issubclass(SequenceError, ValueError)


def test_a_dark_stack_passes_and_decodes_to_nothing(renderer: Renderer) -> None:
    codec = codec_from_name("gray", renderer.projector_size)
    stack = np.zeros((codec.n_frames, 16, 16), np.uint8)
    codec.check_sequence(stack)
    assert not codec.decode(stack).valid.any()


# --- real captures ---------------------------------------------------------------------------------------------


@pytest.mark.realdata
def test_slstudio_calibration_frames_are_refused_as_a_gray_scan(slstudio_dir: Path) -> None:
    calib = load_rig_calibration(slstudio_dir / "calibration" / "calibration.xml")
    size = calib.model.projector.size
    gray = codec_from_name("gray", size, **slstudio_gray_params(size))
    phase = codec_from_name("phase_cue", size, **slstudio_calibration_params(size))
    assert gray.n_frames == phase.n_frames == 12
    for folder in sorted((slstudio_dir / "calibration").glob("calseq*")):
        stack, _ = read_image_stack(folder, expected_count=12)
        with pytest.raises(SequenceError, match=r"frame 0 \('white'\) is darker than frame 1 \('black'\)"):
            gray.decode(stack)
        phase.check_sequence(stack)  # as what they are, they pass


@pytest.mark.realdata
def test_slstudio_skull_scan_passes(slstudio_dir: Path) -> None:
    calib = load_rig_calibration(slstudio_dir / "calibration" / "calibration.xml")
    size = calib.model.projector.size
    gray = codec_from_name("gray", size, **slstudio_gray_params(size))
    stack, _ = read_image_stack(slstudio_dir / "skull_gray", expected_count=12)
    gray.check_sequence(stack)


@pytest.mark.realdata
def test_reconstruct_refuses_calibration_frames(slstudio_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "scan"
    result = CliRunner().invoke(
        app,
        [
            "reconstruct",
            str(slstudio_dir / "calibration" / "calseq1"),
            "--calibration",
            str(slstudio_dir / "calibration" / "calibration.xml"),
            "--layout",
            "slstudio",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 1, result.output
    assert "frame 0 ('white') is darker than frame 1 ('black')" in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not out.exists()


def test_a_handful_of_pixels_is_not_judged(renderer: Renderer) -> None:
    codec = codec_from_name("gray", renderer.projector_size, inverse=False)
    readings = np.full((codec.n_frames, 1, MIN_CHECKED_PIXELS - 1), 128, np.uint8)  # light sensors, all mid-grey
    readings[codec.white_index], readings[codec.black_index] = 250, 5
    codec.check_sequence(readings)
    many = np.repeat(readings, 2, axis=2)
    with pytest.raises(SequenceError, match="not two-level"):
        codec.check_sequence(many)
