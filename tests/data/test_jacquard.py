"""The Jacquard loader: real views with masks, depth kinds, grasp lines and their angle sign."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecnn.data import dataset_info
from ecnn.data.images import read_depth, write_depth_tiff
from ecnn.data.jacquard import JacquardDataset, parse_grasps
from ecnn.errors import ConfigError, FormatError, ImageError, LabelError
from ecnn.grasp import GraspBatch, normalize_angle

OBJ = "1a1ec1cfe633adcdebbf11b1629fc16a"
SUFFIXES = ("RGB.png", "mask.png", "perfect_depth.tiff", "stereo_depth.tiff")


@pytest.fixture
def views(shared_data, tmp_path):
    """A copy (symlinks) of the two shared Jacquard views in a writable folder."""
    folder = tmp_path / OBJ
    folder.mkdir()
    for view in (0, 1):
        for suffix in SUFFIXES:
            name = f"{view}_{OBJ}_{suffix}"
            (folder / name).symlink_to(shared_data / "jacquard" / name)
    return tmp_path


def test_real_views_load_with_masks(shared_data):
    ds = JacquardDataset(shared_data / "jacquard")
    assert ds.ids == [f"0_{OBJ}", f"1_{OBJ}"] and ds.object_ids == [OBJ, OBJ]
    for s in ds:
        assert s.rgb.shape == (1024, 1024, 3) and s.depth.dtype == np.float32
        assert s.mask.dtype == bool and 1000 < s.mask.sum() < 0.2 * s.mask.size
        assert s.depth.min() > 1.0 and s.depth.max() < 2.0
        assert s.depth[s.mask].mean() < s.depth[~s.mask].mean()  # the object stands up
        assert s.positives is None and s.meta["filled_pixels"] == 0


def test_stereo_depth_holes_are_filled_and_counted(shared_data):
    raw = read_depth(shared_data / "jacquard" / f"0_{OBJ}_stereo_depth.tiff")
    holes = raw <= 0
    s = JacquardDataset(shared_data / "jacquard", depth="stereo")[0]
    assert s.meta["filled_pixels"] == int(holes.sum()) > 0
    assert s.depth.min() > 1.0 and np.array_equal(s.depth[~holes], raw[~holes])


def test_grasp_lines_angle_sign_and_resize(views):
    (views / OBJ / f"0_{OBJ}_grasps.txt").write_text("512;400;30;100;20\n\n512;600;-90;50;10\n")
    s = JacquardDataset(views)[0]
    assert s.positives.shape == (2, 4, 2) and s.negatives.shape == (0, 4, 2)
    axis = s.positives[0, 1] - s.positives[0, 0]
    # Jacquard's +30 degrees turns clockwise on the screen: the closing axis runs down-right.
    np.testing.assert_allclose(axis, 100 * np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)]))
    g = GraspBatch.from_rectangles(s.positives)
    np.testing.assert_allclose(g.angle, [-np.pi / 6, -np.pi / 2], atol=1e-9)
    np.testing.assert_allclose(g.jaw, [20, 10])
    small = JacquardDataset(views, size=256)[0]
    assert small.rgb.shape == (256, 256, 3) and small.mask.shape == (256, 256)
    gs = GraspBatch.from_rectangles(small.positives)
    np.testing.assert_allclose(gs.width, g.width / 4)
    np.testing.assert_allclose(gs.u, (g.u + 0.5) / 4 - 0.5)
    np.testing.assert_allclose(gs.angle, g.angle, atol=1e-9)
    info = dataset_info(JacquardDataset(views))
    assert (info.samples, info.positives, info.objects) == (2, 2, 1)


@pytest.mark.parametrize(
    ("text", "line"),
    [("1;2;3;4;5\n1;2;3;4\n", 2), ("1;2;x;4;5\n", 1), ("\n1;2;3;0;5\n", 2),
     ("1;2;nan;4;5\n", 1), ("", 1), ("1,2,3,4,5\n", 1)],
)  # fmt: skip
def test_bad_grasp_files_name_file_and_line(views, text, line):
    path = views / OBJ / f"0_{OBJ}_grasps.txt"
    path.write_text(text)
    with pytest.raises(LabelError) as e:
        JacquardDataset(views)[0]
    assert e.value.path == path and e.value.line == line


def test_missing_files_and_bad_depth_are_refused(views):
    ds = JacquardDataset(views)
    (views / OBJ / f"0_{OBJ}_perfect_depth.tiff").unlink()
    with pytest.raises(ImageError, match="missing depth") as e:
        ds[0]
    assert e.value.path.name == f"0_{OBJ}_perfect_depth.tiff"
    depth = np.full((1024, 1024), 1.5, np.float32)
    depth[10, 10] = np.inf
    write_depth_tiff(views / OBJ / f"0_{OBJ}_perfect_depth.tiff", depth)
    with pytest.raises(ImageError, match="infinite"):
        ds[0]
    (views / OBJ / f"1_{OBJ}_mask.png").unlink()
    with pytest.raises(ImageError, match="not found") as e:
        ds[1]
    assert e.value.path.name == f"1_{OBJ}_mask.png"
    info = dataset_info(ds)
    assert info.samples == 0 and len(info.errors) == 2


def test_bad_options_and_folders(tmp_path, shared_data):
    with pytest.raises(ConfigError, match="depth"):
        JacquardDataset(shared_data / "jacquard", depth="fake")
    with pytest.raises(ConfigError, match="size"):
        JacquardDataset(shared_data / "jacquard", size=0)
    with pytest.raises(FormatError):
        JacquardDataset(tmp_path)


@settings(max_examples=200, deadline=None)
@given(st.text(alphabet="0123456789 .-+eEnaNif\n;,x", max_size=80))
def test_fuzz_grasp_parser_raises_only_label_errors(text):
    try:
        g = parse_grasps(text, "fuzz.txt")
    except LabelError as e:
        assert e.path is not None and e.line is not None and e.line >= 1
        return
    assert len(g) >= 1 and np.isfinite(g.data).all()
    assert (g.width > 0).all() and (g.jaw > 0).all()


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0, 1024), st.floats(0, 1024), st.floats(-180, 180),
            st.floats(1, 200), st.floats(1, 50),
        ),
        min_size=1,
        max_size=6,
    )
)  # fmt: skip
def test_grasp_lines_round_trip(rows):
    text = "".join(f"{x!r};{y!r};{t!r};{o!r};{j!r}\n" for x, y, t, o, j in rows)
    g = parse_grasps(text, "grasps.txt")
    a = np.array(rows)
    np.testing.assert_allclose(g.u, a[:, 0])
    np.testing.assert_allclose(g.width, a[:, 3])
    np.testing.assert_allclose(g.jaw, a[:, 4])
    diff = np.abs(normalize_angle(g.angle + np.deg2rad(a[:, 2])))
    assert (diff < 1e-9).all()
