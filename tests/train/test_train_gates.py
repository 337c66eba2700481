"""Gate training reads expert opinions from the cache only, and guards its objects."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ecnn.cache import ExpertCache
from ecnn.cli import main
from ecnn.data.store import SceneStore, SceneWriter
from ecnn.ensemble import Ensemble
from ecnn.errors import CacheError, ConfigError
from ecnn.experts import create, save_weights
from ecnn.train.gates import GateTrainConfig, train_gate

from conftest import make_scene

EXPERTS = ["ggcnn", "gqcnn"]


def _dataset(root, ids=range(600, 612)):
    with SceneWriter(root) as w:
        for k, i in enumerate(ids):
            s = make_scene(f"s{k:03d}", seed=k, size=64, n_grasps=8)
            w.write(s.replace(object_id=f"random:{i:03d}"))
    return SceneStore(root)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("gates")
    ds = _dataset(root / "ds")
    ExpertCache(root / "cache", ds).build([create(n) for n in EXPERTS])
    return root


def _config(root, kind, **kw):
    return GateTrainConfig(
        kind=kind,
        data=str(root / "ds"),
        cache=str(root / "cache"),
        out=str(root / f"{kind}.safetensors"),
        experts=EXPERTS,
        weights="random",
        epochs=3,
        **kw,
    )


@pytest.mark.parametrize("kind", ["constant", "grasp-image", "stacking"])
def test_train_from_cache_and_load(built, kind, monkeypatch):
    from ecnn.experts.base import Expert

    def no_scoring(*a, **k):
        raise AssertionError("gate training must not run the experts")

    monkeypatch.setattr(Expert, "score", no_scoring)
    card = train_gate(_config(built, kind))
    assert card["grasps"]["train"] > 0 and card["grasps"]["validation"] > 0
    assert 0.0 <= card["validation"]["accuracy"] <= 1.0
    assert not set(card["objects"]["train"]) & set(card["objects"]["validation"])
    monkeypatch.undo()
    ens = Ensemble.load(built / f"{kind}.safetensors")
    assert ens.kind == kind and ens.names == EXPERTS
    saved = json.loads((built / f"{kind}.json").read_text())
    assert saved["training"]["seed"] == 0 and saved["sha256"]


def test_training_is_seeded(built):
    a = train_gate(_config(built, "constant", seed=4))
    b = train_gate(_config(built, "constant", seed=4))
    assert a["history"] == b["history"]


def test_calibrated_average(built):
    card = train_gate(_config(built, "average", calibrate=True))
    assert card["kind"] == "calibrated"
    assert Ensemble.load(built / "average.safetensors").calibration is not None


def test_gate_objects_must_differ_from_expert_training_objects(built, tmp_path):
    e = create("ggcnn")
    save_weights(
        e,
        tmp_path / "g.safetensors",
        {"object_ids": {"train": ["random:600", "random:601"], "validation": []}},
    )
    cfg = _config(built, "constant")
    cfg.experts = ["ggcnn"]
    # experts built from that weights file trained on random:600, which the gate set contains
    import ecnn.train.gates as gates

    real = gates.create
    gates.create = lambda name, weights=None: real(name, weights=tmp_path / "g.safetensors")
    try:
        with pytest.raises(ConfigError, match="were used to train expert ggcnn"):
            train_gate(cfg)
    finally:
        gates.create = real


def test_holdout_and_missing_cache_are_refused(tmp_path):
    _dataset(tmp_path / "hold", ids=[905, 906])
    with pytest.raises(ConfigError, match="hold-out"):
        train_gate(
            GateTrainConfig(
                kind="constant",
                data=str(tmp_path / "hold"),
                cache=str(tmp_path / "c"),
                out=str(tmp_path / "o.safetensors"),
                experts=EXPERTS,
            )
        )
    _dataset(tmp_path / "ok", ids=[600, 601, 602])
    with pytest.raises(CacheError, match="no outputs of expert"):
        train_gate(
            GateTrainConfig(
                kind="constant",
                data=str(tmp_path / "ok"),
                cache=str(tmp_path / "c2"),
                out=str(tmp_path / "o.safetensors"),
                experts=EXPERTS,
            )
        )


def test_cli_cache_build_info_and_train_gate(tmp_path, capsys):
    _dataset(tmp_path / "ds", ids=range(600, 606))
    assert (
        main(
            [
                "cache",
                "build",
                "--data",
                str(tmp_path / "ds"),
                "--experts",
                ",".join(EXPERTS),
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["computed"] == {"ggcnn": 6, "gqcnn": 6}
    assert main(["cache", "info", "--cache", str(tmp_path / "ds" / "cache"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert all(v["complete"] for v in info["experts"].values())
    out = tmp_path / "g.safetensors"
    assert (
        main(
            [
                "train",
                "gate",
                "image",
                "--data",
                str(tmp_path / "ds"),
                "--out",
                str(out),
                "--experts",
                ",".join(EXPERTS),
                "--epochs",
                "2",
                "--json",
            ]
        )
        == 0
    )
    card = json.loads(capsys.readouterr().out)
    assert card["kind"] == "image" and "ecnn train gate image" in card["command"]
    assert np.isfinite(card["validation"]["accuracy"])
