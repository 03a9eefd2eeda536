"""The README's commands given wrong-but-plausible inputs: they work, or refuse with one line
naming the mismatch (exit 1, no traceback) and write nothing."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from lightscan._core.files import is_staging_name
from lightscan.calibrate.rig_file import RigCalibration, save_rig_calibration
from lightscan.cli.main import app
from lightscan.geometry.rig_model import RigModel
from lightscan.scan.folder import ScanFolder
from lightscan.scan.workflow import scan_virtual
from lightscan.sim.default_rig import scaled_rig_model

pytestmark = pytest.mark.slow

#: Resolution scale of the virtual rig of the inputs (a 320x256 camera).
RIG_SCALE = 0.25
runner = CliRunner()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("inputs")
    scan_virtual(root / "gray", scene="plane", rig_scale=RIG_SCALE)
    scan_virtual(root / "phase", scene="plane", codec="phase", codec_params={"n_steps": 5}, rig_scale=RIG_SCALE)
    # As many fringe frames as the Gray scan has frames: the frame count alone cannot tell them apart.
    scan_virtual(root / "phase20", scene="plane", codec="phase", codec_params={"n_steps": 20}, rig_scale=RIG_SCALE)
    small, large = scaled_rig_model(RIG_SCALE), scaled_rig_model(2 * RIG_SCALE)
    other = RigModel.single(large.cameras[0], small.projector, small.proj_from_cam(0))
    save_rig_calibration(root / "other_camera_rig.json", RigCalibration(other, source="a rig with a larger camera"))
    return root


def _cases(root: Path, out: Path) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    """Case -> (arguments, words the refusal must contain)."""
    g = root / "gray"
    caps, rig = str(g / "cam0" / "captures"), str(g / "rig.json")
    proj = f"{scaled_rig_model(RIG_SCALE).projector.size.width}x{scaled_rig_model(RIG_SCALE).projector.size.height}"
    return {
        "wrong codec": (["reconstruct", caps, "-c", rig, "--codec", "phase", "--out", str(out)], ("frames", "phase")),
        "wrong layout": (["reconstruct", caps, "-c", rig, "--layout", "slstudio", "--out", str(out)], ("frames",)),
        "phase captures as gray": (
            ["reconstruct", str(root / "phase" / "cam0" / "captures"), "-c", rig, "--codec", "gray", "--out", str(out)],
            ("frames", "gray"),
        ),
        "fringe captures with the Gray frame count as gray": (
            [
                "reconstruct",
                str(root / "phase20" / "cam0" / "captures"),
                "-c",
                rig,
                "--codec",
                "gray",
                "--out",
                str(out),
            ],
            ("frames", "gray"),
        ),
        "rig of another camera size": (
            ["reconstruct", caps, "-c", str(root / "other_camera_rig.json"), "--out", str(out)],
            ("calibration", "x"),
        ),
        "scan manifest as calibration": (
            ["reconstruct", caps, "-c", str(g / "manifest.json"), "--out", str(out)],
            ("lightscan-rig", "lightscan-scan"),
        ),
        "scan folder as decode captures": (
            ["decode", str(g), "--projector-size", proj, "--out", str(out)],
            ("frames",),
        ),
        "capture folder as a scan (measure)": (["measure", "sphere", caps], ("manifest",)),
        "scan folder as a cloud": (["cloud", "clean", str(g), "--out", str(out) + ".ply"], ("PLY",)),
        "gray scan as calibration frames": (
            ["calibrate", "rig", caps, "--projector-size", proj, "--out", str(out)],
            ("sub-folders",),
        ),
        "rig file as batch spec": (["batch", rig], (".toml",)),
        "a one-camera scan to fuse": (["cloud", "fuse", str(g), "--out", str(out) + ".ply"], ("two or more cameras",)),
        "a rig file as stereo calibration": (
            ["reconstruct", str(g), "--stereo-calibration", rig, "--projector-size", proj, "--out", str(out)],
            ("stereo",),
        ),
        "a capture folder to mesh": (["cloud", "mesh", caps, "--out", str(out) + ".ply"], ("cloud.ply",)),
        "a capture folder to render": (["cloud", "render", caps, "--out", str(out) + ".png"], ("cloud.ply",)),
        "a cloud converted to an unknown format": (
            ["cloud", "convert", str(g / "cloud.ply"), str(out) + ".docx"],
            (".ply", ".docx"),
        ),
        "one scan to register": (["cloud", "register", str(g), "--out", str(out)], ("at least two",)),
        "a misspelt codec to compare": (["compare", str(out), "--codecs", "grey"], ("grey", "gray")),
        "a rig file as LED calibration": (["photometric", "live", rig], ("calibration.json",)),
        "a scan folder as LED calibration": (
            ["photometric", "measure", str(g), "--out", str(out)],
            ("calibration.json",),
        ),
        "scan folder as reconstruct captures": (["reconstruct", str(g), "--out", str(out)], ()),
    }


CASES = list(_cases(Path("r"), Path("o")))


@pytest.mark.parametrize("case", CASES)
def test_wrong_input_works_or_refuses_cleanly(inputs: Path, tmp_path: Path, case: str) -> None:
    out = tmp_path / "out"
    args, words = _cases(inputs, out)[case]
    result = runner.invoke(app, args)
    assert result.exit_code in (0, 1), result.output
    assert "Traceback" not in result.output
    if result.exit_code == 0:  # it works: the output is complete
        if out.is_dir():
            ScanFolder.open(out)
        return
    lines = [line for line in result.output.strip().splitlines() if line.strip()]
    assert lines[-1].startswith("error:"), result.output
    for word in words:
        assert word in result.output, f"{case}: the refusal does not name {word!r}: {result.output}"
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith("out") or is_staging_name(p.name)]
    assert not leftovers, f"{case}: a refused command left {leftovers}"
