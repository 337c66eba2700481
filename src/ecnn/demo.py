"""The main job (``ecnn demo``, ``make demo``): the whole ECNN pipeline on fresh data.

Bundled expert weights; a gate-train set and a test set generated on their own objects; the
expert-output cache; every combiner trained from it; the accuracy table on the test objects;
Panda grasp trials on the trial objects; ``report.md`` and ``report.html``. Everything is seeded.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ecnn.cache import ExpertCache
from ecnn.data import open_dataset
from ecnn.ensemble import Ensemble
from ecnn.errors import ConfigError
from ecnn.evaluate.figures import accuracy_bars, gate_weights
from ecnn.evaluate.run import evaluate, table
from ecnn.experts import bundled_weights, create
from ecnn.experts.registry import DEFAULT_WEIGHTS
from ecnn.fileio import write_json
from ecnn.report import write_report
from ecnn.sim.generate import generate
from ecnn.sim.scene import SceneConfig
from ecnn.sim.sensors import sensor_model
from ecnn.train.gates import GateTrainConfig, train_gate
from ecnn.trial import TrialSettings, markdown, run_trials

log = logging.getLogger(__name__)
EXPERTS = ("ggcnn", "ggcnn-rgb", "gqcnn", "grconvnet")
COMBINERS = (
    ("average", False),
    ("constant", False),
    ("image", False),
    ("grasp-image", False),
    ("average", True),
    ("stacking", False),
)
"""(gate kind, calibrate): the paper's four combiners, then calibrated averaging and stacking."""


@dataclass(frozen=True)
class DemoSize:
    """How big each step is."""

    gate_scenes: int
    test_scenes: int
    grasps_per_scene: int
    gate_epochs: int
    bootstrap_rounds: int
    trial_objects: str
    trial_poses: int


FULL = DemoSize(150, 120, 16, 40, 1000, "trial", 3)
QUICK = DemoSize(16, 12, 12, 3, 100, "cube,duck", 1)


def _experts() -> list[Any]:
    missing = [n for n in EXPERTS if DEFAULT_WEIGHTS not in bundled_weights(n)]
    if missing:
        raise ConfigError(f"no bundled {DEFAULT_WEIGHTS} weights for {missing}; run `make weights`")
    return [create(n, weights=DEFAULT_WEIGHTS) for n in EXPERTS]


def run_demo(
    out: str | Path,
    quick: bool = False,
    seed: int = 0,
    workers: int = 2,
    sensor: str = "clean",
    appearance: str = "default",
) -> dict[str, Any]:
    """Run every step into ``out``; returns the evaluation, the trials and the timings.

    ``sensor`` and ``appearance`` set the simulator's camera for the data and the trials.
    """
    camera = SceneConfig(sensor=sensor_model(sensor), appearance=appearance)
    size = QUICK if quick else FULL
    out = Path(out)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def step(name: str) -> None:
        nonlocal t0
        timings[name] = round(time.perf_counter() - t0, 1)
        log.info("demo: %s done in %.1f s", name, timings[name])
        t0 = time.perf_counter()

    experts = _experts()
    data = {"gate-train": out / "data" / "gate-train", "test": out / "data" / "test"}
    generated = {}
    for k, (name, folder) in enumerate(data.items()):
        scenes = size.gate_scenes if name == "gate-train" else size.test_scenes
        generated[name] = generate(
            folder,
            name,
            scenes,
            size.grasps_per_scene,
            seed=seed + k,
            workers=workers,
            scene=camera,
        )
    step("generate")
    caches = {name: out / "cache" / name for name in data}
    for name, folder in data.items():
        cache = ExpertCache(caches[name], open_dataset(folder))
        todo = len(cache.dataset)
        cache.build(
            experts, lambda it, n=name, t=todo: tqdm(it, total=t, desc=f"cache {n}", disable=None)
        )
    step("cache")
    ensembles = out / "ensemble"
    cards = []
    for kind, calibrate in COMBINERS:
        name = "calibrated" if calibrate else kind
        cards.append(
            train_gate(
                GateTrainConfig(
                    kind,
                    str(data["gate-train"]),
                    str(caches["gate-train"]),
                    str(ensembles / f"{name}.safetensors"),
                    experts=list(EXPERTS),
                    weights=DEFAULT_WEIGHTS,
                    calibrate=calibrate,
                    epochs=size.gate_epochs,
                    seed=seed,
                    command=f"ecnn demo{' --quick' if quick else ''} --out {out}",
                )
            )
        )
    step("train gates")
    evaluation = evaluate(
        data["test"], [ensembles], cache=caches["test"], rounds=size.bootstrap_rounds, seed=seed
    )
    names = ["calibrated" if calibrate else kind for kind, calibrate in COMBINERS]
    loaded = [Ensemble.load(ensembles / f"{n}.safetensors", experts=experts) for n in names]
    test_set = open_dataset(data["test"])
    figures = [
        accuracy_bars(evaluation, out / "accuracy.png"),
        gate_weights(test_set, loaded[names.index("grasp-image")], out / "gates.png"),
    ]
    step("evaluate")
    policies = list(EXPERTS) + [e.kind for e in loaded]
    trials = run_trials(
        loaded,
        policies,
        TrialSettings(
            size.trial_objects,
            size.trial_poses,
            seed=seed,
            robot="panda",
            sensor=sensor,
            appearance=appearance,
        ),
        lambda jobs: tqdm(jobs, desc="trials", unit="scene", disable=None),
    )
    step("trials")
    result = {
        "quick": quick,
        "seed": seed,
        "generated": generated,
        "gates": cards,
        "evaluation": evaluation,
        "trials": trials,
        "timings_s": timings,
    }
    write_json(out / "demo.json", result)
    write_report(out, result, figures)
    step("report")
    result["timings_s"] = timings
    return result


def summary_text(result: dict[str, Any]) -> str:
    """The two tables, as printed at the end of the demo."""
    return (
        f"Accuracy on test objects (95 % interval over scenes):\n\n"
        f"{table(result['evaluation'])}\n\n"
        f"Panda grasp trials (successes / trials):\n\n{markdown(result['trials'])}"
    )
