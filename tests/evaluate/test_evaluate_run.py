"""ecnn evaluate: one table row per expert, per combiner and the oracle bound."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ecnn.cache import ExpertCache
from ecnn.cli import main
from ecnn.data.store import SceneStore, SceneWriter
from ecnn.errors import ConfigError
from ecnn.evaluate.run import evaluate, table
from ecnn.experts import create
from ecnn.train.gates import GateTrainConfig, train_gate

from conftest import make_scene

EXPERTS = ["ggcnn", "gqcnn"]


def _dataset(root, ids):
    with SceneWriter(root) as w:
        for k, i in enumerate(ids):
            s = make_scene(f"s{k:03d}", seed=100 + k, size=64, n_grasps=8)
            w.write(s.replace(object_id=f"random:{i:03d}"))
    return SceneStore(root)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    gate_ds = _dataset(root / "gate", range(600, 608))
    ExpertCache(root / "gate" / "cache", gate_ds).build([create(n) for n in EXPERTS])
    for kind in ("average", "constant"):
        train_gate(
            GateTrainConfig(
                kind,
                str(root / "gate"),
                str(root / "gate" / "cache"),
                str(root / "ens" / f"{kind}.safetensors"),
                experts=EXPERTS,
                weights="random",
                epochs=2,
            )
        )
    test_ds = _dataset(root / "test", range(750, 756))
    ExpertCache(root / "test" / "cache", test_ds).build([create(n) for n in EXPERTS])
    return root


def test_rows_for_experts_combiners_and_oracle(setup):
    result = evaluate(setup / "test", [setup / "ens"], cache=setup / "test" / "cache", rounds=50)
    rows = result["rows"]
    assert list(rows) == ["ggcnn", "gqcnn", "average", "constant", "oracle"]
    assert result["grasps"] == 6 * 8
    best = max(rows[n]["accuracy"]["value"] for n in EXPERTS)
    assert rows["oracle"]["accuracy"]["value"] >= best
    for name in ("ggcnn", "average"):
        a = rows[name]["accuracy"]
        assert a["low"] <= a["value"] <= a["high"]
    assert "ggcnn" in result["detection"] and "gqcnn" not in result["detection"]
    assert "| oracle |" in table(result)
    # without a cache the experts run, with the same result
    again = evaluate(setup / "test", [setup / "ens"], rounds=50)
    assert np.isclose(
        again["rows"]["average"]["accuracy"]["value"], rows["average"]["accuracy"]["value"]
    )


def test_cli_writes_table_and_figure(setup, tmp_path, capsys):
    assert (
        main(
            [
                "evaluate",
                "--data",
                str(setup / "test"),
                "--ensemble",
                str(setup / "ens"),
                "--cache",
                str(setup / "test" / "cache"),
                "--rounds",
                "20",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["best_expert"] in EXPERTS
    assert (tmp_path / "accuracy.png").stat().st_size > 1000
    assert len(doc["figures"]) == 1  # no image gate among average and constant
    assert "| average |" in (tmp_path / "evaluation.md").read_text()


def test_no_ensemble_files_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="no ensemble files"):
        evaluate(tmp_path, [tmp_path])
