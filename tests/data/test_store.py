"""The project's own scene format: atomic, resumable writes and lazy reads."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile

import numpy as np
import pytest

from ecnn.cli import main
from ecnn.data.sample import Sample
from ecnn.data.store import MANIFEST, SceneStore, SceneWriter
from ecnn.errors import DataError, FormatError, ImageError
from ecnn.grasp import GraspBatch

from conftest import make_scene


def test_write_read_round_trip(tmp_path):
    scenes = [make_scene(f"s{i:03d}", seed=i) for i in range(3)]
    with SceneWriter(tmp_path / "ds", meta={"seed": 7}) as w:
        for s in scenes:
            w.write(s)
    store = SceneStore(tmp_path / "ds")
    assert len(store) == 3 and store.ids == ["s000", "s001", "s002"]
    assert store.meta == {"seed": 7}
    assert store.object_ids == ["random:000", "random:001", "random:002"]
    for orig, got in zip(scenes, store, strict=True):
        assert np.array_equal(orig.rgb, got.rgb) and np.array_equal(orig.depth, got.depth)
        assert np.array_equal(orig.mask, got.mask) and got.grasps == orig.grasps
        assert np.array_equal(orig.labels, got.labels)
        assert np.array_equal(orig.positives, got.positives)
        assert np.array_equal(orig.grasp_info["analytic"], got.grasp_info["analytic"])
        assert got.camera.intrinsics == orig.camera.intrinsics
        assert got.meta == orig.meta and got.object_id == orig.object_id
    assert store.entry(1)["grasps"] == 5


def test_resume_indexes_scene_files_missing_from_manifest(tmp_path):
    root = tmp_path / "ds"
    w = SceneWriter(root, meta={"a": 1}, flush_every=100)
    w.write(make_scene("s000"))
    w.write(make_scene("s001", seed=1))
    # killed before the manifest was flushed: the manifest knows no scenes
    assert json.loads((root / MANIFEST).read_text())["scenes"] == {}
    store = SceneStore(root)
    assert store.ids == ["s000", "s001"]
    w2 = SceneWriter(root, meta={"a": 1})
    assert "s001" in w2 and len(w2) == 2


def test_half_written_files_are_never_read(tmp_path):
    root = tmp_path / "ds"
    with SceneWriter(root) as w:
        w.write(make_scene("s000"))
    (root / "scenes" / ".s001.npz.abc.tmp.npz").write_bytes(b"partial")
    assert SceneStore(root).ids == ["s000"]


def test_resume_with_other_settings_is_refused(tmp_path):
    SceneWriter(tmp_path, meta={"seed": 1}).flush()
    with pytest.raises(FormatError, match="other settings"):
        SceneWriter(tmp_path, meta={"seed": 2})


def test_bad_folders_and_versions(tmp_path):
    with pytest.raises(FormatError, match="manifest.json"):
        SceneStore(tmp_path)
    (tmp_path / MANIFEST).write_text(json.dumps({"format": "ecnn-scenes", "version": 99}))
    with pytest.raises(FormatError, match="version 99"):
        SceneStore(tmp_path)
    (tmp_path / MANIFEST).write_text("{not json")
    with pytest.raises(DataError, match=r"manifest.json:1: invalid JSON"):
        SceneStore(tmp_path)


def test_corrupt_scene_file_is_reported_not_hidden(tmp_path):
    root = tmp_path / "ds"
    with SceneWriter(root) as w:
        w.write(make_scene("s000"))
    (root / "scenes" / "s001.npz").write_bytes(b"garbage")
    store = SceneStore(root)
    assert store.ids == ["s000"]
    assert len(store.problems) == 1 and "s001.npz" in store.problems[0]


def test_invalid_samples_are_refused_before_writing(tmp_path):
    bad = make_scene("s000")
    bad.depth[0, 0] = -np.inf
    with SceneWriter(tmp_path) as w, pytest.raises(ImageError, match="infinite"):
        w.write(bad)
    assert not list((tmp_path / "scenes").iterdir())
    s = Sample(rgb=np.zeros((4, 4, 3), np.uint8), depth=np.ones((4, 4), np.float32))
    with SceneWriter(tmp_path) as w, pytest.raises(DataError, match="scene id"):
        w.write(s)


def test_unwritable_folder_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DataError, match="file"):
        SceneWriter(blocker / "ds")


def test_malformed_manifests_are_format_errors(tmp_path):
    root = tmp_path / "ds"
    with SceneWriter(root) as w:
        w.write(make_scene("s0"))
    manifest = json.loads((root / MANIFEST).read_text())
    entry = manifest["scenes"]["s0"]
    for scenes in ([], {"s0": ["x"]}, {"s0": {**entry, "file": "../../elsewhere.npz"}}):
        (root / MANIFEST).write_text(json.dumps({**manifest, "scenes": scenes}))
        with pytest.raises(FormatError, match=MANIFEST):
            SceneStore(root)
    (root / MANIFEST).write_text(json.dumps({**manifest, "meta": 3}))
    with pytest.raises(FormatError, match="must be JSON objects"):
        SceneStore(root)
    (root / MANIFEST).write_text(json.dumps({**manifest, "expected": 5}))
    with pytest.raises(FormatError, match="'expected' must be a list"):
        SceneStore(root)


def test_damaged_scene_files_are_data_errors(tmp_path):
    root = tmp_path / "ds"
    with SceneWriter(root) as w:
        w.write(make_scene("s0"))
    npz = root / "scenes/s0.npz"
    good = npz.read_bytes()
    with zipfile.ZipFile(npz) as z:
        info = z.getinfo("rgb.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    damaged = bytearray(good)
    damaged[start + 8 : start + 40] = b"\xff" * 32  # the deflate stream of rgb.npy
    npz.write_bytes(bytes(damaged))
    with pytest.raises(DataError, match="not a readable scene file") as e:
        SceneStore(root)[0]
    assert e.value.path == npz
    buf = io.BytesIO()
    np.savez_compressed(buf, header=np.frombuffer(b"[1, 2]", np.uint8), rgb=np.zeros((2, 2, 3)))
    npz.write_bytes(buf.getvalue())
    with pytest.raises(DataError, match="not a readable scene file"):
        SceneStore(root)[0]
    flagged = bytearray(good)  # every entry flagged as encrypted in the central directory
    at = flagged.find(b"PK\x01\x02")
    while at >= 0:
        flagged[at + 8] |= 1
        at = flagged.find(b"PK\x01\x02", at + 4)
    npz.write_bytes(bytes(flagged))
    with pytest.raises(DataError, match="not a readable scene file"):
        SceneStore(root)[0]
    with zipfile.ZipFile(npz, "w") as z:  # an .npy header numpy cannot tokenize
        z.writestr("header.npy", b"\x93NUMPY\x01\x00\x10\x00{'shape': (3,     \n")
    with pytest.raises(DataError, match="not a readable scene file"):
        SceneStore(root)[0]


def _with_dense(s: Sample, n: int = 6) -> Sample:
    rng = np.random.default_rng(3)
    dense = GraspBatch.create(rng.uniform(10, 50, n), rng.uniform(10, 50, n), 0.57, 12.0, 0.5)
    return s.replace(dense_grasps=dense, dense_quality=rng.uniform(0, 1, n).astype(np.float32))


def test_dense_labels_round_trip_and_old_files_still_load(tmp_path):
    with SceneWriter(tmp_path / "ds") as w:
        w.write(_with_dense(make_scene("s000")))
        w.write(make_scene("s001", seed=1))  # a scene without dense labels (an older file)
    store = SceneStore(tmp_path / "ds")
    dense, plain = store[0], store[1]
    assert dense.dense_grasps == _with_dense(make_scene("s000")).dense_grasps
    assert dense.dense_quality.dtype == np.float32 and len(dense.dense_quality) == 6
    assert plain.dense_grasps is None and plain.dense_quality is None


def test_dense_labels_must_match_their_grasps(tmp_path):
    s = _with_dense(make_scene("s000"))
    for bad, match in (
        (s.replace(dense_quality=None), "together"),
        (s.replace(dense_quality=s.dense_quality[:3]), "shape"),
        (s.replace(dense_quality=s.dense_quality + 2), r"\[0, 1\]"),
    ):
        with SceneWriter(tmp_path) as w, pytest.raises(ImageError, match=match):
            w.write(bad)
    assert not list((tmp_path / "scenes").iterdir())


def test_scene_files_are_deterministic_and_hashed_in_the_manifest(tmp_path):
    for root in (tmp_path / "a", tmp_path / "b"):
        with SceneWriter(root) as w:
            w.write(make_scene("s000"))
    a, b = (p / "scenes" / "s000.npz" for p in (tmp_path / "a", tmp_path / "b"))
    assert a.read_bytes() == b.read_bytes()
    entry = SceneStore(tmp_path / "a").entry(0)
    assert entry["sha256"] == hashlib.sha256(a.read_bytes()).hexdigest()
    assert entry["bytes"] == a.stat().st_size
    assert SceneStore(tmp_path / "a").content_hash(0) == entry["sha256"]


def test_dataset_info_says_what_a_half_written_folder_lacks(tmp_path, capsys):
    root = tmp_path / "ds"
    w = SceneWriter(root, expected=["s000", "s001", "s002"], flush_every=100)
    w.write(make_scene("s000"))  # then killed: the manifest does not list s000 yet
    (root / "scenes" / ".s001.npz.x1y2.tmp.npz").write_bytes(b"half a scene")
    assert main(["dataset", "info", str(root), "--json"]) == 0
    check = json.loads(capsys.readouterr().out)["completeness"]
    assert check["complete"] is False
    assert (check["scenes_expected"], check["scenes_present"]) == (3, 1)
    assert check["scenes_missing"] == ["s001", "s002"] and check["not_in_manifest"] == ["s000"]
    assert check["temp_files"] == ["scenes/.s001.npz.x1y2.tmp.npz"]
    assert main(["dataset", "info", str(root)]) == 0
    text = capsys.readouterr().out
    assert "complete: no (1 scenes present, 3 expected)" in text
    assert "2 expected scenes without a file: s001, s002" in text
    assert "1 orphan temporary files" in text
    w.__exit__(None, None, None)
    with SceneWriter(root, expected=["s000", "s001", "s002"]) as w:  # the resumed run
        for sid in ("s001", "s002"):
            w.write(make_scene(sid))
    assert SceneStore(root).check()["complete"]
    (root / "scenes" / "s002.npz").write_bytes((root / "scenes" / "s001.npz").read_bytes())
    assert SceneStore(root).check()["checksum_mismatch"] == ["s002"]
