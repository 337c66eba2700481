"""The registry: create by name, weights by tag or path, strict loading, user experts."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from ecnn.data.sample import Sample
from ecnn.errors import ConfigError, WeightsError
from ecnn.experts import (
    Expert,
    NetworkInput,
    available,
    bundled_weights,
    create,
    register,
    registry,
    save_weights,
    unregister,
)
from ecnn.grasp import GraspBatch

from conftest import lift_quality, make_scene


def test_four_experts_with_exact_sizes():
    assert {"ggcnn", "ggcnn-rgb", "gqcnn", "grconvnet"} <= set(available())
    published = {"ggcnn": 62_420, "ggcnn2": 66_676, "grconvnet": 479_156}
    for name, n in published.items():  # the published four-head networks
        assert create(name, bins=None).parameter_count == n
    sizes = {"ggcnn": 66_032, "ggcnn2": 67_152, "grconvnet": 480_976, "gqcnn": 631_410}
    for name, n in sizes.items():  # the default: the angle-resolved head of 16 bins
        assert create(name).parameter_count == n
    assert create("ggcnn-rgb").module.conv1.in_channels == 3
    assert create("grconvnet", channels=32).module.conv1.out_channels == 32
    assert {n: create(n).inputs for n in ("ggcnn", "ggcnn-rgb", "gqcnn", "grconvnet")} == {
        "ggcnn": "depth", "ggcnn-rgb": "rgb", "gqcnn": "depth", "grconvnet": "rgbd"}  # fmt: skip


def test_unknown_name_and_bad_options():
    with pytest.raises(ConfigError, match="known: .*ggcnn"):
        create("alexnet")
    with pytest.raises(ConfigError, match="bad options"):
        create("ggcnn", channels=3)


def test_random_init_is_seeded_and_leaves_the_global_rng_alone():
    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    a = create("ggcnn")
    after = torch.rand(1)
    b = create("ggcnn")
    assert torch.equal(expected, after)
    assert all(torch.equal(a.module.state_dict()[k], v) for k, v in b.module.state_dict().items())


def test_save_and_load_by_path_reproduces_the_expert(tmp_path):
    s = make_scene(size=128)
    e = create("grconvnet", crop=100)
    lift_quality(e.module, 0.5)
    w = save_weights(e, tmp_path / "grconvnet-mine.safetensors", {"options": {"crop": 100}})
    card = json.loads((tmp_path / "grconvnet-mine.json").read_text())
    assert (
        card["sha256"] == w.sha256
        and card["expert"] == "grconvnet"
        and card["tag"] == "grconvnet-mine"
    )
    back = create("grconvnet", weights=tmp_path / "grconvnet-mine.safetensors")
    assert back.input_adapter.crop == 100  # options come from the model card
    assert back.fingerprint == e.fingerprint
    np.testing.assert_array_equal(back.score(s, s.grasps), e.score(s, s.grasps))
    assert back.weights.sha256 == w.sha256
    assert create("grconvnet", weights=str(w.file), crop=128).input_adapter.crop == 128


def test_bundled_tags_and_missing_tag(tmp_path, monkeypatch):
    monkeypatch.setattr(registry, "WEIGHTS_DIR", tmp_path)
    save_weights(create("ggcnn"), tmp_path / "ggcnn-test.safetensors", {"tag": "test"})
    save_weights(create("ggcnn-rgb"), tmp_path / "ggcnn-rgb-v1.safetensors", {"tag": "v1"})
    assert sorted(bundled_weights("ggcnn")) == ["test"]  # not ggcnn-rgb's file
    assert sorted(bundled_weights("ggcnn-rgb")) == ["v1"]
    assert create("ggcnn", weights="test").weights.tag == "test"
    with pytest.raises(WeightsError, match=r"no bundled weights 'v2'; available: \['test'\]"):
        create("ggcnn", weights="v2")


def test_weights_of_another_architecture_name_the_keys(tmp_path):
    gg = save_weights(create("ggcnn"), tmp_path / "gg.safetensors")
    with pytest.raises(WeightsError, match=r"missing: bn1\..*unexpected: convt1\.bias"):
        create("grconvnet", weights=gg.file)
    rgb = save_weights(create("ggcnn-rgb"), tmp_path / "rgb.safetensors")
    with pytest.raises(
        WeightsError, match=r"shape: conv1.weight: file \(32, 3, 9, 9\) vs model \(32, 1, 9, 9\)"
    ):
        create("ggcnn", weights=rgb.file)
    narrow = save_weights(create("grconvnet", channels=8), tmp_path / "narrow.safetensors")
    with pytest.raises(WeightsError, match=r"shape: .*\(\+\d+ more\)"):
        create("grconvnet", weights=narrow.file)


def test_bad_weight_files(tmp_path):
    with pytest.raises(WeightsError, match="no such weights file"):
        create("ggcnn", weights=tmp_path / "none.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a safetensors file")
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        create("ggcnn", weights=junk)
    w = save_weights(create("ggcnn"), tmp_path / "ok.safetensors")
    card = json.loads((tmp_path / "ok.json").read_text())
    (tmp_path / "ok.json").write_text(json.dumps({**card, "sha256": "0" * 64}))
    with pytest.raises(WeightsError, match="differs from its model card"):
        create("ggcnn", weights=w.file)
    with pytest.raises(ConfigError, match=".safetensors"):
        save_weights(create("ggcnn"), tmp_path / "x.pt")


# --- a user's own expert: a toy network and two adapters --------------------------------


class PatchInput:
    """Input adapter: the 9x9 depth patch around each grasp centre, minus the grasp depth."""

    def settings(self) -> dict[str, Any]:
        return {"type": "patch", "side": 9}

    def __call__(
        self, observations: Sequence[Sample], grasps: Sequence[GraspBatch]
    ) -> NetworkInput:
        patches = []
        for obs, g in zip(observations, grasps, strict=True):
            padded = np.pad(obs.depth, 4, mode="edge")
            for u, v, d in zip(
                np.rint(g.u).astype(int), np.rint(g.v).astype(int), g.depth, strict=True
            ):
                patches.append(padded[v : v + 9, u : u + 9].ravel() - d)
        x = torch.from_numpy(np.asarray(patches, dtype=np.float32).reshape(-1, 81))
        return NetworkInput((x,), [len(g) for g in grasps])


class SigmoidOutput:
    """Output adapter: sigmoid of one logit per grasp."""

    def settings(self) -> dict[str, Any]:
        return {"type": "sigmoid"}

    def __call__(self, outputs, network_input, grasps) -> list[np.ndarray]:
        p = torch.sigmoid(outputs[0][:, 0]).double().numpy()
        return np.split(p, np.cumsum(network_input.context)[:-1])


def toy_factory(hidden: int = 8) -> Expert:
    net = nn.Sequential(nn.Linear(81, hidden), nn.ReLU(), nn.Linear(hidden, 1))
    return Expert(
        "toy", net, PatchInput(), SigmoidOutput(), inputs="depth", config={"hidden": hidden}
    )


def test_register_a_user_expert_with_two_adapters(tmp_path):
    register("toy", toy_factory, inputs="depth", description="toy patch MLP")
    try:
        with pytest.raises(ConfigError, match="already registered"):
            register("toy", toy_factory, inputs="depth")
        e = create("toy", hidden=4)
        scenes = [make_scene("a", 0, size=64, n_grasps=6), make_scene("b", 1, size=64, n_grasps=3)]
        q = e.score_many(scenes, [s.grasps for s in scenes])
        assert [len(x) for x in q] == [6, 3]
        assert all(((x > 0) & (x < 1)).all() for x in q)
        assert e.parameter_count == 81 * 4 + 4 + 4 + 1
        w = save_weights(e, tmp_path / "toy-1.safetensors", {"options": {"hidden": 4}})
        again = create("toy", weights=w.file)
        assert again.fingerprint == e.fingerprint != create("toy").fingerprint
    finally:
        unregister("toy")
    assert "toy" not in available()


@pytest.mark.parametrize("card", [[1, 2], {"options": [1]}, {"tag": 7}])
def test_malformed_model_cards_are_weights_errors(tmp_path, card):
    w = save_weights(create("ggcnn"), tmp_path / "ok.safetensors")
    (tmp_path / "ok.json").write_text(json.dumps(card))
    with pytest.raises(WeightsError, match="ok.json"):
        create("ggcnn", weights=w.file)
