"""Grasp trials: every policy on the same scene and candidates, counted per object."""

from __future__ import annotations

import json

import pytest

from ecnn.ensemble import Ensemble
from ecnn.errors import ConfigError
from ecnn.experts import create
from ecnn.gating import create as create_gate
from ecnn.trial import TrialSettings, markdown, run_trials


@pytest.fixture(scope="module")
def ensembles():
    experts = [create("ggcnn"), create("gqcnn")]
    return [
        Ensemble(experts, create_gate("average", 2)),
        Ensemble(experts, create_gate("constant", 2)),
    ]


def test_same_scene_same_candidates_for_every_policy(ensembles):
    settings = TrialSettings(objects="cube", poses=2, seed=1, robot="hand", candidates=16)
    out = run_trials(ensembles, ["ggcnn", "gqcnn", "average", "constant"], settings)
    assert out["trials_per_policy"] == 2 and len(out["trials"]) == 8
    by = {(t["policy"], t["pose"]): t for t in out["trials"]}
    for pose in range(2):
        # a constant gate at its start is the average: same grasp, same outcome
        assert by[("average", pose)]["grasp"] == by[("constant", pose)]["grasp"]
        assert by[("average", pose)]["outcome"] == by[("constant", pose)]["outcome"]
    assert sum(out["totals"].values()) == sum(t["outcome"] == "success" for t in out["trials"])
    assert "| total |" in markdown(out)
    again = run_trials(ensembles, ["gqcnn"], settings)
    assert [t["grasp"] for t in again["trials"]] == [
        t["grasp"] for t in out["trials"] if t["policy"] == "gqcnn"
    ]


def test_unknown_policy_and_robot(ensembles):
    with pytest.raises(ConfigError, match="neither an expert"):
        run_trials(ensembles, ["grasp-image"], TrialSettings(objects="cube", poses=1))
    with pytest.raises(ConfigError, match="--arm"):
        run_trials(ensembles, ["average"], TrialSettings(objects="cube", robot="ur5"))


def test_cli_uses_the_bundled_ensemble(capsys):
    from ecnn.cli import main

    assert main(["trial", "--objects", "cube", "--poses", "1", "--arm", "hand", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["policies"] == [
        "ggcnn",
        "ggcnn-rgb",
        "gqcnn",
        "grconvnet",
        "average",
        "calibrated",
        "constant",
        "grasp-image",
        "image",
        "stacking",
    ]
    assert doc["trials_per_policy"] == 1 and len(doc["trials"]) == 10


def test_wilson_interval():
    from ecnn.trial import wilson

    p, lo, hi = wilson(26, 30)
    assert p == pytest.approx(26 / 30) and lo == pytest.approx(0.7032, abs=1e-3)
    assert hi == pytest.approx(0.9469, abs=1e-3)
    assert wilson(0, 10)[1] == pytest.approx(0.0, abs=1e-12)


def test_trials_run_with_the_realsense_sensor_and_refuse_unknown_ones(ensembles):
    settings = TrialSettings(
        objects="cube", poses=1, seed=1, robot="hand", candidates=16, sensor="realsense"
    )
    out = run_trials(ensembles, ["ggcnn", "average"], settings)
    assert out["settings"]["sensor"] == "realsense" and len(out["trials"]) == 2
    with pytest.raises(ConfigError, match="--sensor"):
        run_trials(ensembles, ["average"], TrialSettings(objects="cube", sensor="kinect"))
    with pytest.raises(ConfigError, match="--appearance"):
        run_trials(ensembles, ["average"], TrialSettings(objects="cube", appearance="neon"))


@pytest.mark.parametrize("command", ["trial", "demo"])
def test_cli_passes_the_sensor_through(command, tmp_path, capsys):
    from ecnn.cli import main

    args = [command, "--sensor", "kinect"] + (["--out", str(tmp_path)] if command == "demo" else [])
    assert main(args) == 2
    assert "kinect" in capsys.readouterr().err
