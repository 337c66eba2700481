"""Leak guard: provenance of expert and gate cards, inheritance through --init, refusal."""

from __future__ import annotations

import pytest

from ecnn.errors import OverlapError
from ecnn.evaluate.provenance import (
    card_complete,
    expert_provenance,
    footnotes,
    gate_provenance,
    inherit,
    leak_check,
    mark,
    row_flags,
)
from ecnn.experts import create
from ecnn.experts.registry import DEFAULT_WEIGHTS


def test_inherit_merges_the_init_objects():
    pre = {"train": ["random:400", "random:401"], "validation": ["random:450"]}
    init_card = {"object_ids": pre, "init": None}
    ids, prov = inherit({"train": ["random:000"], "validation": ["random:038"]}, init_card)
    assert ids == {
        "train": ["random:000", "random:400", "random:401"],
        "validation": ["random:038", "random:450"],
    }
    assert prov["complete"] and prov["init_object_ids"] == pre
    assert card_complete({"object_ids": ids, "init": {"path": "x"}, "provenance": prov})
    # an init whose card records no objects (imported weights) leaves provenance incomplete
    _, prov = inherit({"train": ["random:000"], "validation": []}, {"origin": "Cornell"})
    assert not prov["complete"]
    # a card made before provenance was recorded: an --init, own objects only
    assert not card_complete({"object_ids": ids, "init": {"path": "runs/gq.safetensors"}})
    assert not card_complete({})


def test_expert_and_gate_provenance():
    untrained = expert_provenance(create("ggcnn"))
    assert untrained.complete and not untrained.objects
    bundled = expert_provenance(create("ggcnn", weights=DEFAULT_WEIGHTS))
    assert bundled.complete and "random:000" in bundled.objects
    gate = gate_provenance({"combiner": {"kind": "constant"}}, "c.safetensors")
    assert not gate.complete and "no gate-train objects" in gate.note
    trained = gate_provenance(
        {"combiner": {"kind": "constant"}, "training": {"objects": {"train": ["random:600"]}}},
        "c.safetensors",
    )
    assert trained.complete and trained.objects == {"random:600"}


def test_overlap_is_refused_naming_objects_and_model_unless_allowed():
    experts = [create("ggcnn", weights=DEFAULT_WEIGHTS)]
    gates = {
        "constant": gate_provenance(
            {"combiner": {"kind": "constant"}, "training": {"objects": {"train": ["random:600"]}}},
            "ens/constant.safetensors",
        )
    }
    with pytest.raises(OverlapError, match=r"random:600.*gate constant \(ens/constant") as e:
        leak_check(["random:600", "random:750"], experts, gates, "--data test")
    assert "--data test" in str(e.value) and "--allow-overlap" in str(e.value)
    with pytest.raises(OverlapError, match=r"random:001.*expert ggcnn"):
        leak_check(["random:001"], experts, gates, "--data test")
    leak = leak_check(["random:600"], experts, gates, "--data test", allow_overlap=True)
    assert leak["overlap"] and leak["models"]["constant"]["overlap"] == ["random:600"]
    flags = row_flags(leak, ["ggcnn", "constant"])
    assert flags == {"provenance": True, "overlap": ["random:600"]}
    assert mark({"name": "constant", **flags}) == "constant‡"
    assert any(line.startswith("‡ overlap allowed") for line in footnotes(leak))
    clean = leak_check(["random:750"], experts, gates, "--data test")
    assert not clean["overlap"] and not footnotes(clean)
