"""Codec registry: build by name, round trip through to_dict / codec_from_dict, presets, public names."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lightscan.patterns as patterns
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.patterns import (
    CODEC_FAMILIES,
    Codec,
    CodecFamily,
    GrayCodeCodec,
    codec_from_dict,
    codec_from_name,
    register_codec_family,
    slstudio_gray_params,
)

SIZE = ImageSize(1000, 700)


@pytest.mark.parametrize("name", ["gray", "binary"])
def test_codec_from_name(name: str) -> None:
    codec = codec_from_name(name, SIZE, axes="uv", inverse=False)
    assert isinstance(codec, GrayCodeCodec) and isinstance(codec, Codec)
    assert codec.name == name and codec.params.code == name
    assert codec.projector_size == SIZE
    assert codec.n_frames == 10 + 10 + 2


@pytest.mark.parametrize(
    "params",
    [
        {},
        {"axes": "uv", "inverse": False, "classify": "bounds", "bounds_margin": 0.25},
        {"references": "first", "drop_lsb": 2, "min_contrast": 7.5},
        {"classify": "global", "global_threshold": 90.0},
    ],
)
@pytest.mark.parametrize("name", ["gray", "binary"])
def test_round_trip_to_dict_from_dict(name: str, params: dict) -> None:
    codec = codec_from_name(name, SIZE, **params)
    data = json.loads(json.dumps(codec.to_dict()))
    assert data["name"] == name
    again = codec_from_dict(data)
    assert type(again) is type(codec)
    assert again.params == codec.params
    assert again.frame_labels() == codec.frame_labels()
    np.testing.assert_array_equal(again.generate(), codec.generate())


def test_unknown_codec_name_lists_the_registered_ones() -> None:
    with pytest.raises(
        InputError, match=r"name: expected a registered codec, one of 'gray', 'binary'.*got 'de_bruijn'"
    ):
        codec_from_name("de_bruijn", SIZE)
    with pytest.raises(InputError, match="'gray', 'binary'"):
        codec_from_dict({"name": "de_bruijn", "projector_size": SIZE.to_dict()})


def test_bad_parameters_and_data() -> None:
    with pytest.raises(InputError, match=r"unknown parameters \['stripes'\]"):
        codec_from_name("gray", SIZE, stripes=3)
    with pytest.raises(InputError, match="code"):
        codec_from_name("gray", SIZE, code="binary")
    with pytest.raises(InputError, match="axes: expected one of"):
        codec_from_name("binary", SIZE, axes="w")
    with pytest.raises(InputError, match="'name' key"):
        codec_from_dict({"projector_size": SIZE.to_dict()})
    with pytest.raises(InputError, match="projector_size"):
        codec_from_name("gray", (1000, 700))  # type: ignore[arg-type]


def test_slstudio_preset() -> None:
    size = ImageSize(1824, 1140)
    params = slstudio_gray_params(size)
    assert params == {"axes": "u", "inverse": False, "references": "first", "drop_lsb": 1}
    codec = codec_from_name("gray", size, **params)
    assert codec.n_frames == 12
    assert codec.frame_labels()[:3] == ("white", "black", "u bit 10")
    assert codec.frame_labels()[-1] == "u bit 1"
    assert codec.params.method == "per_pixel"
    with pytest.raises(InputError, match="drop_lsb"):
        slstudio_gray_params(ImageSize(1, 1))


def test_register_a_family() -> None:
    family = CodecFamily(
        "gray_copy",
        lambda size, **kw: codec_from_name("gray", size, **kw),
        lambda data: codec_from_dict({**data, "name": "gray"}),
        "test entry",
    )
    register_codec_family(family)
    try:
        assert codec_from_name("gray_copy", SIZE).n_frames == 22
        with pytest.raises(InputError, match="already registered"):
            register_codec_family(family)
        register_codec_family(family, replace=True)
    finally:
        CODEC_FAMILIES.pop("gray_copy")
    assert "gray_copy" not in CODEC_FAMILIES


def test_public_names() -> None:
    expected = {
        "CODEC_FAMILIES",
        "Codec",
        "CodecFamily",
        "GrayCodeCodec",
        "GrayCodeParams",
        "codec_from_dict",
        "codec_from_name",
        "gray_decode",
        "gray_encode",
        "n_code_bits",
        "register_codec_family",
        "slstudio_gray_params",
    }
    assert expected <= set(patterns.__all__)
    for name in patterns.__all__:
        assert hasattr(patterns, name)
    import lightscan.decode as decode

    assert {"Correspondence", "classify", "contrast_mask", "reorder_free_running"} <= set(decode.__all__)
    for name in decode.__all__:
        assert hasattr(decode, name)
