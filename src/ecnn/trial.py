"""Grasp trials in simulation, the paper's Table I: every policy on the same scenes.

For each object and pose one scene is drawn (seeded by ``(seed, object, pose)``); every policy
sees the same overhead RGB-D image and the same candidate set (antipodal samples on the depth
image, without the object mask, plus each generative expert's proposals, their gripper depth
set as the sampler sets it), picks its best
candidate, and the robot executes it from the same saved simulator state. A policy is an expert
alone (its own quality) or a combiner (the ensemble quality). The camera's sensor model and
appearance are settings (``--sensor``, ``--appearance``); the sampler and the gripper depth read
the sensed depth with its holes inpainted, as a robot would.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ecnn.ensemble import Ensemble
from ecnn.errors import ConfigError
from ecnn.experts.adapters import fill_invalid_depth
from ecnn.sim.arm import PandaArm
from ecnn.sim.hand import FloatingHand
from ecnn.sim.objects import parse_objects
from ecnn.sim.outcome import Outcome
from ecnn.sim.sampler import place_grasps, sample_grasps
from ecnn.sim.scene import SceneConfig, SimScene
from ecnn.sim.sensors import sensor_model

ROBOTS = ("panda", "hand")


@dataclass(frozen=True)
class TrialSettings:
    """What every scene of a trial run shares."""

    objects: str = "trial"
    poses: int = 3
    repeats: int = 1
    seed: int = 0
    robot: str = "panda"
    candidates: int = 64
    proposals: int = 5
    sensor: str = "clean"
    appearance: str = "default"


def policy_scorers(
    ensembles: Sequence[Ensemble], policies: Sequence[str]
) -> dict[str, Callable[[Any, Any, np.ndarray], np.ndarray]]:
    """For each policy name, a function (observation, grasps, expert qualities) -> quality."""
    names = ensembles[0].names
    by_kind = {e.kind: e for e in ensembles}
    scorers: dict[str, Callable[[Any, Any, np.ndarray], np.ndarray]] = {}
    for policy in policies:
        if policy in names:
            k = names.index(policy)
            scorers[policy] = lambda obs, g, q, k=k: q[:, k]
        elif policy in by_kind:
            ens = by_kind[policy]
            scorers[policy] = lambda obs, g, q, ens=ens: ens.combine(obs, g, q).quality
        else:
            raise ConfigError(
                f"--policies: {policy!r} is neither an expert ({', '.join(names)}) "
                f"nor a combiner of the ensemble ({', '.join(by_kind)})"
            )
    return scorers


def run_trials(
    ensembles: Sequence[Ensemble],
    policies: Sequence[str],
    settings: TrialSettings,
    progress: Callable[[Iterable], Iterable] = lambda x: x,
) -> dict[str, Any]:
    """Run every policy on every scene; returns per-object counts, totals and each trial."""
    if settings.robot not in ROBOTS:
        raise ConfigError(f"--arm must be one of {ROBOTS}, got {settings.robot!r}")
    if settings.poses < 1 or settings.repeats < 1:
        raise ConfigError("--poses and --repeats must be >= 1")
    scorers = policy_scorers(ensembles, policies)
    config = SceneConfig(sensor=sensor_model(settings.sensor), appearance=settings.appearance)
    objects = parse_objects(settings.objects)
    base = ensembles[0]
    jobs = [(o, p) for o in range(len(objects)) for p in range(settings.poses * settings.repeats)]
    trials = []
    for o, pose in progress(jobs):
        spec = objects[o]
        rng = np.random.default_rng(np.random.SeedSequence([settings.seed, o, pose]))
        with SimScene(config) as sim:
            robot = PandaArm(sim.client) if settings.robot == "panda" else FloatingHand(sim.client)
            obj = sim.drop(spec, rng)
            robot.park()
            sample = sim.observe(obj, rng).replace(mask=None)
            seen = fill_invalid_depth(sample.depth, "inpaint", spec.object_id)
            cand, _ = sample_grasps(
                seen, sim.camera, settings.candidates, rng, antipodal_fraction=1.0
            )
            grasps, scored = base.propose(
                sample,
                cand,
                settings.proposals,
                place=lambda g, d=seen, cam=sim.camera: place_grasps(d, cam, g),
            )
            state = sim.save()
            for policy, score in scorers.items():
                q = score(sample, grasps, scored.experts)
                best = int(np.argmax(q))
                sim.restore(state)
                pose_w = sim.camera.to_world(grasps[best : best + 1])[0]
                result = robot.execute(pose_w, obj.body)
                trials.append(
                    {
                        "object": spec.object_id,
                        "pose": pose,
                        "policy": policy,
                        "grasp": grasps.data[best].tolist(),
                        "quality": float(q[best]),
                        "outcome": result.outcome.name.lower(),
                    }
                )
            if hasattr(robot, "close"):
                robot.close()
    return summarize(trials, list(scorers), [o.object_id for o in objects], settings)


def summarize(
    trials: list[dict[str, Any]], policies: list[str], objects: list[str], settings: TrialSettings
) -> dict[str, Any]:
    """Successes per object and policy, totals, and the best policy of each row."""
    table: dict[str, dict[str, int]] = {o: dict.fromkeys(policies, 0) for o in objects}
    for t in trials:
        table[t["object"]][t["policy"]] += t["outcome"] == Outcome.SUCCESS.name.lower()
    per_object = settings.poses * settings.repeats
    totals = {p: sum(row[p] for row in table.values()) for p in policies}
    n = per_object * len(objects)
    return {
        "success_rate": {
            p: dict(zip(("value", "low", "high"), wilson(k, n), strict=True))
            for p, k in totals.items()
        },
        "settings": settings.__dict__,
        "policies": policies,
        "trials_per_object": per_object,
        "table": table,
        "totals": totals,
        "trials_per_policy": per_object * len(objects),
        "best": {
            o: [p for p in policies if row[p] == max(row.values())] for o, row in table.items()
        },
        "trials": trials,
    }


def markdown(result: dict[str, Any]) -> str:
    """The trial table as Markdown; the best policy of each row in bold."""
    policies = result["policies"]
    n = result["trials_per_object"]
    lines = ["| object | " + " | ".join(policies) + " |", "|---" * (len(policies) + 1) + "|"]
    for obj, row in result["table"].items():
        cells = [
            f"**{row[p]}/{n}**" if p in result["best"][obj] else f"{row[p]}/{n}" for p in policies
        ]
        lines.append(f"| {obj} | " + " | ".join(cells) + " |")
    total = result["trials_per_policy"]
    best_total = max(result["totals"].values())
    cells = [
        f"**{v}/{total}**" if v == best_total else f"{v}/{total}" for v in result["totals"].values()
    ]
    lines.append("| total | " + " | ".join(cells) + " |")
    rates = [result["success_rate"][p] for p in policies]
    lines.append(
        "| rate, 95 % CI | "
        + " | ".join(f"{r['value']:.2f} [{r['low']:.2f}, {r['high']:.2f}]" for r in rates)
        + " |"
    )
    return "\n".join(lines)


def wilson(successes: int, trials: int, z: float = 1.96) -> tuple[float, float, float]:
    """Success rate and its Wilson score interval (95 % by default)."""
    if trials == 0:
        return float("nan"), float("nan"), float("nan")
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return p, float(centre - half), float(centre + half)
