"""The main job (``ecnn demo``, ``make demo``): the paper's protocol on fresh simulator data.

The bundled experts come from their own source domains (see their model cards). The user's
robot is the **deployment domain**: the 7-DoF Panda arm labels the grasps and the camera is the
``realsense`` sensor model. A small labelled set of it (gate-train objects 600-749) trains
every combiner from the expert-output cache, and the best expert, chosen on the gates'
validation objects, is fine-tuned on the same set as the baseline a user would try instead.
Unseen test objects (750-899) of that domain give the main table, and Panda trials on the trial
objects (the paper's Table I) run in it. A **control domain** close to the experts' sources
(clean depth, floating-hand labels) repeats data, cache, combiners and evaluation for a second
table. Everything is seeded; random_urdfs 900-999 are never used.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ecnn.cache import ExpertCache
from ecnn.data import open_dataset
from ecnn.ensemble import Ensemble
from ecnn.errors import ConfigError
from ecnn.evaluate.figures import accuracy_bars, gate_weights
from ecnn.evaluate.provenance import leak_check
from ecnn.evaluate.run import (
    ON_VALIDATION,
    ensemble_files,
    evaluate,
    gate_provenances,
    gate_records,
    table,
    usage_table,
    validation_choice,
)
from ecnn.experts import Expert, bundled_weights, create
from ecnn.experts.registry import DEFAULT_WEIGHTS, resolve_weights
from ecnn.fileio import write_json
from ecnn.report import write_report
from ecnn.sim.generate import generate
from ecnn.sim.objects import parse_objects
from ecnn.sim.scene import SceneConfig
from ecnn.sim.sensors import sensor_model
from ecnn.train.experts import TrainConfig, train_expert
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
class Domain:
    """Where the gate-train and test grasps come from: sensor model, appearance, robot and the
    scenes' materials and light (``conditions``, :mod:`ecnn.sim.conditions`)."""

    name: str
    sensor: str
    appearance: str
    robot: str
    description: str
    conditions: str = "opaque"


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
    finetune_epochs: int
    control_scenes: tuple[int, int]


FULL = DemoSize(150, 120, 16, 40, 1000, "trial", 9, 6, (100, 80))
QUICK = DemoSize(16, 12, 12, 3, 100, "cube,duck", 1, 1, (10, 8))


def domains(
    sensor: str = "realsense", appearance: str = "default", conditions: str = "opaque"
) -> tuple[Domain, Domain]:
    """The deployment domain (``sensor``, ``appearance``, ``conditions``, Panda-arm labels) and
    the control."""
    deployment = Domain(
        "deployment",
        sensor,
        appearance,
        "arm",
        f"{sensor} depth sensor, {appearance} appearance, {conditions} conditions, labels from "
        "the 7-DoF Panda arm",
        conditions,
    )
    control = Domain(
        "control", "clean", "default", "hand", "clean depth, labels from the floating Panda hand"
    )
    return deployment, control


def _experts() -> list[Expert]:
    missing = [n for n in EXPERTS if DEFAULT_WEIGHTS not in bundled_weights(n)]
    if missing:
        raise ConfigError(f"no bundled {DEFAULT_WEIGHTS} weights for {missing}; run `make weights`")
    return [create(n, weights=DEFAULT_WEIGHTS) for n in EXPERTS]


def _combiners(
    folder: Path, gate_data: Path, cache: Path, epochs: int, seed: int, command: str
) -> list[dict[str, Any]]:
    cards = []
    for kind, calibrate in COMBINERS:
        name = "calibrated" if calibrate else kind
        config = GateTrainConfig(
            kind,
            str(gate_data),
            str(cache),
            str(folder / f"{name}.safetensors"),
            experts=list(EXPERTS),
            weights=DEFAULT_WEIGHTS,
            calibrate=calibrate,
            epochs=epochs,
            seed=seed,
            command=command,
        )
        cards.append(train_gate(config))
    return cards


def finetune(
    name: str, gate_data: Path, out: Path, epochs: int, seed: int, command: str
) -> tuple[Expert, dict[str, Any]]:
    """The bundled expert ``name`` fine-tuned on the gate-train grasps' physics labels."""
    config = TrainConfig(
        expert=name,
        data=str(gate_data),
        out=str(out / f"{name}-finetuned.safetensors"),
        epochs=epochs,
        seed=seed,
        batch_size=64 if name == "gqcnn" else 8,
        lr=1e-4,
        patience=3,
        val_fraction=0.2,
        label="physics",
        init=str(resolve_weights(name, DEFAULT_WEIGHTS).file),
        command=command,
    )
    config.resume = Path(config.out).with_suffix(".ckpt").exists()
    card = train_expert(config)
    return create(name, weights=config.out), card


def run_domain(
    out: Path,
    domain: Domain,
    experts: list[Expert],
    scenes: tuple[int, int],
    size: DemoSize,
    seed: int,
    workers: int,
    command: str,
    step: Callable[[str], None],
    fine_tune: bool,
) -> dict[str, Any]:
    """Data, cache, combiners, (fine-tuned baseline) and evaluation of one domain."""
    camera = SceneConfig(
        sensor=sensor_model(domain.sensor),
        appearance=domain.appearance,
        conditions=domain.conditions,
    )
    data = {"gate-train": out / "data" / "gate-train", "test": out / "data" / "test"}
    generated = {}
    for k, (objects, folder) in enumerate(data.items()):
        generated[objects] = generate(
            folder,
            objects,
            scenes[k],
            size.grasps_per_scene,
            seed=seed + k,
            workers=workers,
            robot=domain.robot,
            scene=camera,
            dense=0,
        )
    step(f"{domain.name}: generate")
    caches = {name: out / "cache" / name for name in data}
    for name, folder in data.items():
        cache = ExpertCache(caches[name], open_dataset(folder))
        total = len(cache.dataset)
        label = f"cache {domain.name} {name}"
        cache.build(experts, lambda it, t=total, d=label: tqdm(it, total=t, desc=d, disable=None))
    step(f"{domain.name}: cache")
    ensembles = out / "ensemble"
    cards = _combiners(
        ensembles, data["gate-train"], caches["gate-train"], size.gate_epochs, seed, command
    )
    step(f"{domain.name}: train gates")
    best = validation_choice([{"training": card} for card in cards], EXPERTS)
    baselines, tuned = {}, None
    if fine_tune:
        expert, tuned = finetune(
            best, data["gate-train"], out / "finetuned", size.finetune_epochs, seed, command
        )
        baselines[f"{best}-finetuned"] = expert
        step(f"{domain.name}: fine-tune {best}")
    evaluation = evaluate(
        data["test"],
        [ensembles],
        cache=caches["test"],
        rounds=size.bootstrap_rounds,
        seed=seed,
        baselines=baselines,
    )
    step(f"{domain.name}: evaluate")
    return {
        "domain": domain.__dict__,
        "generated": generated,
        "gates": cards,
        "finetuned": tuned,
        "evaluation": evaluation,
        "ensembles": str(ensembles),
        "data": {k: str(v) for k, v in data.items()},
    }


def run_demo(
    out: str | Path,
    quick: bool = False,
    seed: int = 0,
    workers: int = 2,
    sensor: str = "realsense",
    appearance: str = "default",
    conditions: str = "opaque",
) -> dict[str, Any]:
    """Run every step into ``out``; returns both domains' evaluations, the trials, timings.

    ``sensor``, ``appearance`` and ``conditions`` set the deployment domain's camera and
    scenes (data and trials).
    """
    size = QUICK if quick else FULL
    out = Path(out)
    command = f"ecnn demo{' --quick' if quick else ''} --out {out} --seed {seed}"
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def step(name: str) -> None:
        nonlocal t0
        timings[name] = round(time.perf_counter() - t0, 1)
        log.info("demo: %s done in %.1f s", name, timings[name])
        t0 = time.perf_counter()

    deployment, control = domains(sensor, appearance, conditions)
    experts = _experts()
    main = run_domain(
        out / "deployment",
        deployment,
        experts,
        (size.gate_scenes, size.test_scenes),
        size,
        seed,
        workers,
        command,
        step,
        fine_tune=True,
    )
    second = run_domain(
        out / "control", control, experts, size.control_scenes, size, seed + 2, workers, command,
        step, fine_tune=False,
    )  # fmt: skip
    evaluation = main["evaluation"]
    names = ["calibrated" if calibrate else kind for kind, calibrate in COMBINERS]
    folder = Path(main["ensembles"])
    loaded = [Ensemble.load(folder / f"{n}.safetensors", experts=experts) for n in names]
    figures = [
        accuracy_bars(evaluation, out / "accuracy.png"),
        gate_weights(
            open_dataset(main["data"]["test"]),
            loaded[names.index("grasp-image")],
            out / "gates.png",
        ),
    ]
    chosen = evaluation["best_expert"]
    picked_on_validation = evaluation["best_expert_selected_on"] == ON_VALIDATION
    files = ensemble_files([folder])
    leak = leak_check(
        [o.object_id for o in parse_objects(size.trial_objects)],
        experts,
        gate_provenances(files, gate_records(files), loaded),
        "trial objects",
    )
    trials = run_trials(
        loaded,
        list(EXPERTS) + [e.kind for e in loaded],
        TrialSettings(
            size.trial_objects,
            size.trial_poses,
            seed=seed,
            robot="panda",
            sensor=deployment.sensor,
            appearance=deployment.appearance,
            conditions=deployment.conditions,
        ),
        lambda jobs: tqdm(jobs, desc="trials", unit="scene", disable=None),
        chosen=chosen if picked_on_validation else None,
        leak=leak,
    )
    step("trials")
    result = {
        "quick": quick,
        "seed": seed,
        "generated": main["generated"],
        "gates": main["gates"],
        "finetuned": main["finetuned"],
        "domain": main["domain"],
        "evaluation": evaluation,
        "control": {k: second[k] for k in ("domain", "generated", "gates", "evaluation")},
        "trials": trials,
        "timings_s": timings,
    }
    write_json(out / "demo.json", result)
    write_report(out, result, figures)
    step("report")
    result["timings_s"] = timings
    return result


def summary_text(result: dict[str, Any]) -> str:
    """The tables, as printed at the end of the demo."""
    interval = "95 % interval over test objects"
    return (
        f"Deployment domain ({result['domain']['description']}), accuracy on test objects "
        f"({interval}):\n\n{table(result['evaluation'])}\n\n"
        f"Gate usage on the deployment test grasps (mean weight, top-expert share):\n\n"
        f"{usage_table(result['evaluation'])}\n\n"
        f"Control domain ({result['control']['domain']['description']}):\n\n"
        f"{table(result['control']['evaluation'])}\n\n"
        f"Panda grasp trials, deployment domain (successes / trials):\n\n"
        f"{markdown(result['trials'])}"
    )
