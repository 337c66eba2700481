"""Export to the Cornell layout: loads back with the Cornell loader, same input -> same bytes."""

from __future__ import annotations

import glob

import numpy as np
import pytest
import tifffile

from ecnn.data.cornell import CornellDataset
from ecnn.data.export import export_cornell, rectangles_of
from ecnn.data.sample import FAILURE, INVALID, SUCCESS
from ecnn.data.store import SceneStore, SceneWriter
from ecnn.errors import DataError

from conftest import make_scene


def make_store(root, n=3):
    """A store with rectangle samples, one grasps-only sample and one without positives."""
    with SceneWriter(root) as w:
        for i in range(n):
            w.write(make_scene(f"s{i}", seed=i))
        only = make_scene("t_grasps", seed=7, n_grasps=6)
        labels = np.array([SUCCESS, FAILURE, INVALID, SUCCESS, FAILURE, FAILURE], np.int8)
        w.write(only.replace(positives=None, negatives=None, labels=labels))
        w.write(make_scene("u_none", seed=8).replace(positives=None, negatives=None,
                                                     labels=np.zeros(5, np.int8)))  # fmt: skip
    return SceneStore(root)


def test_export_loads_back_as_cornell(tmp_path):
    store = make_store(tmp_path / "store")
    report = export_cornell(store, tmp_path / "out")
    assert report.written == 4 and report.errors == []
    assert report.skipped == ["u_none: no positive grasp"]
    back = CornellDataset(tmp_path / "out")
    assert back.ids == ["00/pcd0000", "00/pcd0001", "00/pcd0002", "00/pcd0003"]
    assert len(glob.glob(str(tmp_path / "out" / "*" / "pcd*cpos.txt"))) == 4  # GG-CNN's glob
    for k in range(4):
        orig, got = store[k], back[k]
        assert np.array_equal(orig.rgb, got.rgb) and np.array_equal(orig.depth, got.depth)
        pos, neg = rectangles_of(orig)
        np.testing.assert_allclose(got.positives, pos, atol=5e-4)
        np.testing.assert_allclose(got.negatives, neg, atol=5e-4)
    grasps_only = store[3]
    pos, neg = rectangles_of(grasps_only)
    assert (len(pos), len(neg)) == (2, 3)
    np.testing.assert_allclose(pos, grasps_only.grasps.rectangles()[[0, 3]])


def test_export_is_deterministic_and_timestamp_free(tmp_path):
    store = make_store(tmp_path / "store", n=2)
    export_cornell(store, tmp_path / "a")
    export_cornell(store, tmp_path / "b")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*"))
    assert files == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*"))
    assert len(files) == 14
    for name in files:
        if (tmp_path / "a" / name).is_file():
            assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    with tifffile.TiffFile(tmp_path / "a" / "00" / "pcd0000d.tiff") as t:
        tags = {tag.name for tag in t.pages[0].tags.values()}
        assert "DateTime" not in tags and t.pages[0].dtype == np.float32


def test_export_into_earlier_export_or_other_folder(tmp_path):
    store = make_store(tmp_path / "store", n=3)
    export_cornell(store, tmp_path / "out")
    smaller = make_store(tmp_path / "store2", n=1)
    assert export_cornell(smaller, tmp_path / "out").written == 2
    assert len(CornellDataset(tmp_path / "out")) == 2
    assert not (tmp_path / "out" / "00" / "pcd0003r.png").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("keep me")
    with pytest.raises(DataError, match="not empty"):
        export_cornell(store, tmp_path / "other")
