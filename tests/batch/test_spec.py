"""Batch spec: TOML parsing, expansion by seed, stable item keys, paths from the spec's folder, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan.batch.spec import (
    BatchSpec,
    CaptureItem,
    CleanStep,
    MeasureStep,
    Pipeline,
    VirtualItems,
    VirtualScan,
    load_spec,
    parse_spec,
)

SPEC = """
version = 1
[output]
store = "out/store"
[run]
retries = 3
memory_limit = "1GiB"
workers = 2
[[virtual]]
scene = "plane"
codec = "gray"
rig_scale = 0.125
seed = 10
count = 4
[[virtual]]
scene = "sphere"
codec = "phase"
codec_params = {steps = 4}
count = 2
[[captures]]
path = "lines/part-1"
[[captures]]
path = "memory://bucket/part-2"
calibration = "rig.json"
codec = {name = "gray"}
[pipeline]
steps = ["decode", "reconstruct", "clean", "measure"]
clean = {std_ratio = 2.5}
measure = {inspection = "flatness", roi = "pixels:0,0,20,20", upper_limit = 0.1}
"""


def test_toml_spec_expands_and_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "batch.toml"
    path.write_text(SPEC)
    spec = load_spec(path)
    items = spec.items()
    assert len(items) == 4 + 2 + 2
    assert [i.seed for i in items[:4] if isinstance(i, VirtualScan)] == [10, 11, 12, 13]
    assert isinstance(items[4], VirtualScan) and items[4].codec_params == {"steps": 4} and items[4].seed == 0
    # relative local paths are taken from the spec's folder, URLs are kept as they are
    assert spec.store == str((tmp_path / "out/store").resolve())
    assert isinstance(items[6], CaptureItem) and items[6].path == str((tmp_path / "lines/part-1").resolve())
    assert isinstance(items[7], CaptureItem) and items[7].path == "memory://bucket/part-2"
    assert items[7].calibration == str((tmp_path / "rig.json").resolve())
    assert spec.retries == 3 and spec.memory_limit == "1GiB" and spec.workers == 2
    assert spec.pipeline.clean == CleanStep(std_ratio=2.5)
    assert spec.pipeline.measure is not None and spec.pipeline.measure.upper_limit == 0.1
    again = BatchSpec.from_dict(spec.to_dict())
    assert again == spec
    assert [again.item_key(i) for i in again.items()] == [spec.item_key(i) for i in items]


def test_item_keys_are_unique_stable_and_follow_the_pipeline() -> None:
    a = BatchSpec(store="s", virtual=(VirtualItems(count=3),))
    b = BatchSpec(store="elsewhere", virtual=(VirtualItems(count=3),), retries=5)
    keys = [a.item_key(i) for i in a.items()]
    assert len(set(keys)) == 3
    assert keys == [b.item_key(i) for i in b.items()]  # store and run settings do not change what a scan is
    assert keys[0].startswith("plane-gray-seed0000-")
    c = BatchSpec(store="s", virtual=(VirtualItems(count=3),), pipeline=Pipeline(("decode", "reconstruct", "clean")))
    assert not set(keys) & {c.item_key(i) for i in c.items()}


def test_pipeline_steps_in_order() -> None:
    assert Pipeline(("decode", "reconstruct", "measure")).measure == MeasureStep()
    for steps in (
        ("reconstruct", "decode"),
        ("decode",),
        ("decode", "reconstruct", "measure", "clean"),
        ("decode", "reconstruct", "paint"),
    ):
        with pytest.raises(InputError, match=r"pipeline\.steps"):
            Pipeline(steps)
    with pytest.raises(InputError, match=r"'clean' is not in pipeline\.steps"):
        Pipeline(("decode", "reconstruct"), clean=CleanStep())


def test_measure_step_checks_its_rois() -> None:
    with pytest.raises(InputError, match="step_height needs base_roi and top_roi"):
        MeasureStep("step_height", base_roi="pixels:0,0,5,5")
    with pytest.raises(InputError, match="takes \\['roi'\\]"):
        MeasureStep("flatness", top_roi="pixels:0,0,5,5")
    with pytest.raises(InputError, match="expected one of \\['flatness', 'step_height'\\]"):
        MeasureStep("roundness")
    with pytest.raises(InputError, match="lower <= upper"):
        MeasureStep(lower_limit=2.0, upper_limit=1.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[output]\nstore = 's'\n", "at least one"),
        ("[output]\nstore = 's'\n[[virtual]]\ncount = 0\n", "count: expected an integer >= 1"),
        ("[output]\nstore = 's'\n[[virtual]]\nscene = 'moon'\n", "scene: expected one of"),
        ("[output]\nstore = 's'\n[[virtual]]\ncolour = 1\n", "unknown keys \\['colour'\\]"),
        ("[output]\nstore = 's'\n[run]\nmemory_limit = 'lots'\n[[virtual]]\n", "run.memory_limit"),
        ("[output]\nstore = 's'\n[run]\nretries = -1\n[[virtual]]\n", "run.retries"),
        ("version = 2\n[output]\nstore = 's'\n[[virtual]]\n", "version: expected 1"),
        ("[[virtual]]\n", "missing keys \\['output'\\]"),
        ("[output]\nstore = 's'\n[[virtual]]\n[[virtual]]\n", "more than once"),
        ("[output]\nstore = 's'\n[[captures]]\ncodec = {steps = 3}\npath = 'x'\n", "with a 'name'"),
    ],
)
def test_bad_specs_name_the_parameter(text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        parse_spec(text)


def test_unreadable_spec_files(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="no such file"):
        load_spec(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[output\n")
    with pytest.raises(FileFormatError, match="not valid TOML"):
        load_spec(bad)
    other = tmp_path / "spec.json"
    other.write_text("{}")
    with pytest.raises(FileFormatError, match=r"\.toml, \.yaml or \.yml"):
        load_spec(other)


def test_yaml_spec_matches_toml() -> None:
    yaml = pytest.importorskip("yaml")
    toml_spec = parse_spec(SPEC)
    yaml_spec = parse_spec(yaml.safe_dump(toml_spec.to_dict()), format="yaml")
    assert yaml_spec == toml_spec


def test_public_names() -> None:
    import lightscan.batch

    expected = {"BatchSpec", "CaptureItem", "CleanStep", "MeasureStep", "Pipeline", "VirtualItems", "VirtualScan",
                "load_spec", "parse_spec", "ScanStore", "run_batch", "process_item", "BatchResult", "ItemResult"}  # fmt: skip
    assert expected <= set(lightscan.batch.__all__)
    assert all(hasattr(lightscan.batch, name) for name in lightscan.batch.__all__)
