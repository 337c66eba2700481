"""GG-CNN's and GG-CNN2's published state-dict files import safely and score as GG-CNN does."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from ecnn.cli import main
from ecnn.errors import UnsafePickleError, WeightsError
from ecnn.experts import create
from ecnn.experts.ggcnn import GGCNN
from ecnn.experts.ggcnn2 import GGCNN2
from ecnn.experts.heads import HEADS
from ecnn.experts.published import read_state_dict

from conftest import make_scene

NETWORKS = {"ggcnn": GGCNN, "ggcnn2": GGCNN2}


def published_file(tmp_path, network: str, zip_format: bool = True):
    """A file written as GG-CNN's repository writes its weights: ``torch.save`` of the state
    dict of the published network (its key names and shapes), trained-looking values."""
    torch.manual_seed(1)
    net = NETWORKS[network](1, None)
    with torch.no_grad():
        net.pos_output.bias.fill_(0.5)
    path = tmp_path / f"{network}_epoch_50_statedict.pt"
    torch.save(net.state_dict(), path, _use_new_zipfile_serialization=zip_format)
    return path, net


@pytest.mark.parametrize("network", sorted(NETWORKS))
@pytest.mark.parametrize("zip_format", [True, False])
def test_import_scores_exactly_as_the_published_network(tmp_path, network, zip_format):
    path, net = published_file(tmp_path, network, zip_format)
    assert {k.split(".")[0] for k in net.state_dict()} >= {f"{h}_output" for h in HEADS}
    out = tmp_path / f"{network}.safetensors"
    argv = ["weights", "import", network, str(path), "--out", str(out), "--json"]
    assert main(argv) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["options"] == {"bins": None} and card["object_ids"]["train"] == []
    expert = create(network, weights=out)
    reference = NETWORKS[network](1, None).eval()
    reference.load_state_dict(torch.load(path, weights_only=True))  # our own trusted file
    x = torch.randn(1, 1, 300, 300)
    with torch.inference_mode():
        ours, theirs = expert.module(x), reference(x)
    assert all(torch.equal(a, b) for a, b in zip(ours, theirs, strict=True))
    scene = make_scene(size=320, n_grasps=20)
    q = expert.score(scene, scene.grasps)
    assert q.shape == (20,) and np.isfinite(q).all()


def test_wrong_shapes_and_other_objects_are_refused(tmp_path):
    path, _ = published_file(tmp_path, "ggcnn")
    with pytest.raises(WeightsError, match="do not fit GGCNN2"):
        read_state_dict(path, "ggcnn2")
    state = GGCNN(3, None).state_dict()  # an RGB network is not the published depth one
    torch.save(state, tmp_path / "rgb.pt")
    with pytest.raises(WeightsError, match="shape"):
        read_state_dict(tmp_path / "rgb.pt", "ggcnn")
    torch.save([1, 2, 3], tmp_path / "list.pt")
    with pytest.raises(WeightsError, match="not a state dict"):
        read_state_dict(tmp_path / "list.pt", "ggcnn")


class Boom:
    def __reduce__(self):
        return (print, ("pickle code ran",))


def test_a_state_dict_with_code_in_it_runs_nothing(tmp_path, capsys):
    state = dict(GGCNN(1, None).state_dict())
    state["conv1.weight"] = Boom()
    path = tmp_path / "evil.pt"
    with open(path, "wb") as f:
        torch.save(state, f, pickle_module=pickle, _use_new_zipfile_serialization=False)
    with pytest.raises(UnsafePickleError, match="print, which is not allowed"):
        read_state_dict(path, "ggcnn")
    assert "pickle code ran" not in capsys.readouterr().out
