"""Image-wise, object-wise and k-fold splits: partitions, determinism, objects kept whole."""

from __future__ import annotations

import pytest

from ecnn.data.splits import Split, image_wise, k_fold, object_wise, split_dataset
from ecnn.data.store import SceneStore, SceneWriter
from ecnn.errors import ConfigError

from conftest import make_scene

OBJECTS = [f"obj{i // 3}" for i in range(30)]  # 10 objects, 3 views each


def assert_partition(split: Split, n: int) -> None:
    assert sorted(split.train + split.test) == list(range(n))
    assert split.train == sorted(split.train) and split.test == sorted(split.test)


def test_image_wise_is_a_seeded_shuffle():
    a = image_wise(100, 0.8, seed=1)
    assert_partition(a, 100)
    assert len(a.train) == 80 and a == image_wise(100, 0.8, seed=1)
    assert a != image_wise(100, 0.8, seed=2)
    assert a.train != list(range(80))


def test_object_wise_keeps_objects_whole():
    for seed in (None, 0, 5):
        s = object_wise(OBJECTS, 0.7, seed)
        assert_partition(s, 30)
        assert not {OBJECTS[i] for i in s.train} & {OBJECTS[i] for i in s.test}
        assert len({OBJECTS[i] for i in s.train}) == 7
    sequential = object_wise(OBJECTS, 0.7)
    assert sequential.train == list(range(21))
    assert object_wise(OBJECTS, 0.7, 5) == object_wise(OBJECTS, 0.7, 5)
    assert object_wise(OBJECTS, 0.7, 5) != sequential


def test_k_fold_test_parts_partition_samples_or_objects():
    folds = k_fold(23, k=5, seed=0)
    assert len(folds) == 5
    tests = sorted(i for f in folds for i in f.test)
    assert tests == list(range(23)) and {len(f.test) for f in folds} <= {4, 5}
    for f in folds:
        assert_partition(f, 23)
    by_object = k_fold(30, k=3, seed=0, object_ids=OBJECTS)
    for f in by_object:
        assert_partition(f, 30)
        assert not {OBJECTS[i] for i in f.train} & {OBJECTS[i] for i in f.test}
    assert by_object == k_fold(30, k=3, seed=0, object_ids=OBJECTS)


def test_bad_arguments():
    with pytest.raises(ConfigError, match="train_fraction"):
        image_wise(10, 1.0)
    with pytest.raises(ConfigError, match="k"):
        k_fold(3, k=4)
    with pytest.raises(ConfigError, match="object_ids"):
        k_fold(3, k=2, object_ids=["a"])


def test_split_dataset(tmp_path):
    with SceneWriter(tmp_path / "ds") as w:
        for i in range(6):
            w.write(make_scene(f"s{i}", seed=i // 2))
    store = SceneStore(tmp_path / "ds")
    s = split_dataset(store, "object", 0.4, seed=None)
    assert s == Split([0, 1], [2, 3, 4, 5])
    assert split_dataset(store, "image", 0.5, seed=3) == image_wise(6, 0.5, 3)
    with pytest.raises(ConfigError, match="split kind"):
        split_dataset(store, "scene")
