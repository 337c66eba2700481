"""Depth and RGB readers: float metres, 16-bit millimetres, .npy, units check, bytes input."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
import tifffile
from PIL import Image

from ecnn.data.images import (
    depth_png_bytes,
    read_depth,
    read_rgb,
    valid_depth,
    write_depth_png,
    write_depth_tiff,
    write_png,
)
from ecnn.errors import ConfigError, ImageError


def _depth() -> np.ndarray:
    d = np.full((12, 16), 0.6, np.float32)
    d[3:6, 4:9] = 0.553
    d[0, 0], d[1, 1] = 0.0, np.nan
    return d


def test_every_depth_format_reads_as_the_same_metres(tmp_path):
    d = _depth()
    write_depth_tiff(tmp_path / "f.tiff", d)
    write_depth_png(tmp_path / "mm.png", d)
    mm = np.round(np.nan_to_num(d) * 1000).astype(np.uint16)
    tifffile.imwrite(tmp_path / "mm.tiff", mm)
    np.save(tmp_path / "f.npy", d)
    np.save(tmp_path / "mm.npy", mm)
    assert Image.open(tmp_path / "mm.png").mode.startswith("I")  # a real 16-bit PNG
    for name in ("f.tiff", "mm.png", "mm.tiff", "f.npy", "mm.npy"):
        got = read_depth(tmp_path / name)
        assert got.dtype == np.float32 and got.shape == d.shape, name
        np.testing.assert_allclose(got[2:], d[2:], atol=5e-4, err_msg=name)
        assert got[0, 0] == 0 and not np.nan_to_num(got[1, 1]) > 0, name  # "no reading" kept
    np.testing.assert_array_equal(
        read_depth((tmp_path / "mm.png").read_bytes()), read_depth(tmp_path / "mm.png")
    )


def test_depth_scale_replaces_the_default_units(tmp_path):
    d = _depth()
    quarter_mm = np.round(np.nan_to_num(d) / 0.00025).astype(np.uint16)  # RealSense L515 units
    cv2.imwrite(str(tmp_path / "l515.png"), quarter_mm)
    # read as millimetres it would be 2.4 m: plausible, so only the scale can say otherwise
    assert read_depth(tmp_path / "l515.png")[5, 5] == pytest.approx(4 * 0.553, abs=1e-3)
    with pytest.raises(ImageError, match=r"l515\.png: median depth is 2400 m.*--depth-scale"):
        read_depth(tmp_path / "l515.png", scale=1.0)
    np.testing.assert_allclose(
        read_depth(tmp_path / "l515.png", scale=0.00025)[2:], d[2:], atol=3e-4
    )
    write_depth_tiff(tmp_path / "cm.tiff", d * 100)  # float centimetres
    with pytest.raises(ImageError, match="not metres"):
        read_depth(tmp_path / "cm.tiff")
    assert read_depth(tmp_path / "cm.tiff", scale=0.01)[5, 5] == pytest.approx(0.553, abs=1e-6)
    with pytest.raises(ConfigError, match="--depth-scale"):
        read_depth(tmp_path / "cm.tiff", scale=-1)


def test_wrong_depth_files_name_the_file(tmp_path):
    write_png(tmp_path / "rgb.png", np.zeros((8, 8, 3), np.uint8))
    Image.fromarray(np.full((8, 8), 60, np.uint8)).save(tmp_path / "eight.png")
    np.save(tmp_path / "cube.npy", np.ones((4, 4, 3), np.float32))
    np.save(tmp_path / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "junk.png").write_bytes(b"not an image")
    cases = {
        "rgb.png": "mode 'RGB'",
        "eight.png": "mode 'L'",
        "cube.npy": "shape",
        "objects.npy": "cannot read .npy",  # a pickle inside is never loaded
        "junk.png": "cannot read image",
        "missing.png": "not found",
    }
    for name, reason in cases.items():
        with pytest.raises(ImageError, match=reason) as e:
            read_depth(tmp_path / name)
        assert e.value.path == tmp_path / name
    with pytest.raises(ImageError, match="upload.png"):
        read_depth(b"\x89PNG garbage", name="upload.png")


def test_rgb_png_and_jpeg(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 255, (8, 10, 3), dtype=np.uint8)
    write_png(tmp_path / "c.png", rgb)
    Image.fromarray(rgb).save(tmp_path / "c.jpg", quality=95)
    np.testing.assert_array_equal(read_rgb(tmp_path / "c.png"), rgb)
    assert read_rgb(tmp_path / "c.jpg").shape == (8, 10, 3)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    np.testing.assert_array_equal(read_rgb(buf.getvalue(), name="rgb"), rgb)


def test_depth_png_refuses_what_does_not_fit():
    with pytest.raises(ImageError, match="16 bits"):
        depth_png_bytes(np.full((2, 2), 70.0))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 0.0, -0.2])
def test_valid_depth_finds_any_bad_pixel(bad):
    depth = np.full((30, 40), 0.6, np.float32)
    assert valid_depth(depth) and valid_depth(depth.astype(np.float64))
    depth[17, 3] = bad
    assert not valid_depth(depth)
    depth[17, 3] = 0.6
    assert valid_depth(depth)


def test_valid_depth_of_empty_and_integer_images():
    assert not valid_depth(np.zeros((0, 5), np.float32))
    assert valid_depth(np.full((4, 4), 600, np.uint16))
    assert not valid_depth(np.zeros((4, 4), np.uint16))
