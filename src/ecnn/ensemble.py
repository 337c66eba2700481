"""The ensemble: experts scored side by side, combined as ``y = sum_i g_i(x) * y_i(x)``.

Experts run concurrently in a thread pool of ``workers`` threads (default: one per expert, at
most one per core), and torch's intra-op threads are divided among them, so the ensemble costs
little more than its slowest expert instead of oversubscribing the cores. A generative expert
computes its maps once per image, however many candidates are scored and proposed.
"""

from __future__ import annotations

import hashlib
import itertools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.torch
import torch

from ecnn.data.sample import Sample
from ecnn.errors import ConfigError, FormatError, WeightsError
from ecnn.experts.base import Expert, GenerativeExpert, torch_threads
from ecnn.experts.registry import WEIGHTS_DIR, bundled_weights, create, load_state
from ecnn.fileio import atomic_path, read_json, write_json
from ecnn.gating import Gate, combine
from ecnn.gating import create as create_gate
from ecnn.gating.calibration import PlattCalibration, Stacking
from ecnn.gating.inputs import gate_input
from ecnn.grasp import GraspBatch

CHUNK_MIN = 64
"""A classifier's candidates are split across workers only in chunks of at least this many."""
LONG_FIRST = 100
"""From this many candidates on, classifier chunks are scheduled before the image experts."""


@dataclass
class EnsembleScore:
    """The combined quality ``(N,)``, each expert's quality ``(N, n)`` and the gate's weights
    ``(N, n)`` (None for stacking, which has no per-expert weights)."""

    quality: np.ndarray
    experts: np.ndarray
    weights: np.ndarray | None


class Ensemble:
    """Experts plus a combiner: a :class:`~ecnn.gating.Gate`, or a :class:`Stacking` model.

    ``calibration`` (optional) maps each expert's quality through Platt scaling before the
    combiner sees it.
    """

    def __init__(
        self,
        experts: Sequence[Expert],
        gate: Gate | Stacking,
        calibration: PlattCalibration | None = None,
        workers: int | None = None,
        cores: int | None = None,
    ):
        if not experts:
            raise ConfigError("an ensemble needs at least one expert")
        n_gate = len(gate.coef) if isinstance(gate, Stacking) else gate.n_experts
        if n_gate != len(experts):
            raise ConfigError(f"combiner is for {n_gate} experts, the ensemble has {len(experts)}")
        if calibration is not None and len(calibration.a) != len(experts):
            raise ConfigError(
                f"calibration is for {len(calibration.a)} experts, the ensemble has {len(experts)}"
            )
        self.experts = list(experts)
        self.gate = gate
        self.calibration = calibration
        self.cores = cores or len(os.sched_getaffinity(0))
        self.workers = workers or max(1, min(len(self.experts), self.cores))
        self._pool: ThreadPoolExecutor | None = None

    @property
    def names(self) -> list[str]:
        """The experts' names, in combiner order."""
        return [e.name for e in self.experts]

    @property
    def kind(self) -> str:
        """The combiner's name: a gate kind, ``stacking``, or ``calibrated`` + gate kind."""
        base = "stacking" if isinstance(self.gate, Stacking) else self.gate.kind
        if self.calibration is None:
            return base
        return "calibrated" if base == "average" else f"calibrated-{base}"

    # --- running the experts -------------------------------------------------------------
    def _map(self, fn: Callable, items: Sequence) -> list:
        if self.workers == 1:
            return [fn(x) for x in items]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="ecnn-expert")
        return list(self._pool.map(fn, items))

    def _jobs(self, n: int) -> list[tuple[int, slice | None]]:
        """Work units of the first pass: (expert index, candidate slice or None for maps).

        A classifier's candidates (GQ-CNN's cost grows with their number) are split into one
        chunk per worker, so a dominant expert is spread over the cores instead of leaving
        them idle; with many candidates its chunks go first (longest work first).
        """
        maps = [(i, None) for i, e in enumerate(self.experts) if isinstance(e, GenerativeExpert)]
        parts = max(1, min(self.workers, n // CHUNK_MIN))
        bounds = np.linspace(0, n, parts + 1).astype(int)
        chunks = [
            (i, slice(int(lo), int(hi)))
            for i, e in enumerate(self.experts)
            if not isinstance(e, GenerativeExpert)
            for lo, hi in itertools.pairwise(bounds)
        ]
        return chunks + maps if n >= LONG_FIRST else maps + chunks

    def _run(
        self,
        observation: Sample,
        candidates: GraspBatch,
        k: int,
        place: Callable[[GraspBatch], GraspBatch] | None = None,
    ) -> tuple[GraspBatch, np.ndarray]:
        """Every expert's quality on ``candidates`` plus ``k`` proposals per generative expert.

        First pass, all at once: generative experts compute their maps, propose and read out
        the candidates; the others score chunks of the candidates. Second pass: the proposals.
        """

        def first(job: tuple[int, slice | None]) -> tuple[object, GraspBatch, np.ndarray]:
            e = self.experts[job[0]]
            if job[1] is None:
                m = e.maps(observation)
                props = e.propose(observation, k, m) if k > 0 else GraspBatch.empty()
                return m, props, e.read_out(m, candidates)
            return None, GraspBatch.empty(), e.score(observation, candidates[job[1]])

        def second(job: tuple[Expert, object]) -> np.ndarray:
            e, m = job
            return e.read_out(m, proposals) if m is not None else e.score(observation, proposals)

        jobs = self._jobs(len(candidates))
        with torch_threads(max(1, self.cores // self.workers)):
            results = self._map(first, jobs)
            maps: list[object] = [None] * len(self.experts)
            parts: list[list[np.ndarray]] = [[] for _ in self.experts]
            for (i, part), (m, _, q_part) in zip(jobs, results, strict=True):
                maps[i] = m if part is None else maps[i]
                parts[i].append(q_part)
            proposals = GraspBatch.concat([r[1] for r in results])
            if place is not None:
                proposals = place(proposals)
            q = np.stack([np.concatenate(p) for p in parts], axis=1)
            if len(proposals):
                pending = list(zip(self.experts, maps, strict=True))
                q = np.concatenate([q, np.stack(self._map(second, pending), axis=1)])
        return GraspBatch.concat([candidates, proposals]), q

    def expert_qualities(self, observation: Sample, grasps: GraspBatch) -> np.ndarray:
        """Every expert's quality ``(N, n)`` on the grasps, experts running concurrently."""
        return self._run(observation, grasps, 0)[1]

    # --- combining -----------------------------------------------------------------------
    def combine(
        self, observation: Sample, grasps: GraspBatch, qualities: np.ndarray
    ) -> EnsembleScore:
        """Combine given expert qualities ``(N, n)`` (e.g. read from the cache)."""
        q = np.asarray(qualities, dtype=np.float64)
        if q.shape != (len(grasps), len(self.experts)):
            raise ConfigError(
                f"qualities must be ({len(grasps)}, {len(self.experts)}), got {q.shape}"
            )
        seen = self.calibration(q) if self.calibration is not None else q
        if isinstance(self.gate, Stacking):
            return EnsembleScore(self.gate(seen), q, None)
        self.gate.eval()
        with torch.inference_mode():
            w = self.gate(gate_input(self.gate, observation, grasps), len(grasps))
            y = combine(w.double(), torch.from_numpy(seen), self.gate.mix)
        return EnsembleScore(y.numpy(), q, w.double().numpy())

    def score(self, observation: Sample, grasps: GraspBatch) -> EnsembleScore:
        """Combined quality of each grasp, with each expert's quality and the weights."""
        return self.combine(observation, grasps, self.expert_qualities(observation, grasps))

    def propose(
        self,
        observation: Sample,
        candidates: GraspBatch,
        k: int = 5,
        place: Callable[[GraspBatch], GraspBatch] | None = None,
    ) -> tuple[GraspBatch, EnsembleScore]:
        """Candidates merged with ``k`` proposals per generative expert, all scored, best first.

        ``place`` (e.g. :func:`ecnn.sim.sampler.place_grasps`) sets the proposals' gripper depth
        before they are scored. The returned grasps carry the ensemble quality.
        """
        grasps, q = self._run(observation, candidates, k, place)
        result = self.combine(observation, grasps, q)
        order = np.argsort(-result.quality, kind="stable")
        weights = None if result.weights is None else result.weights[order]
        ranked = EnsembleScore(result.quality[order], result.experts[order], weights)
        return grasps[order].with_quality(ranked.quality), ranked

    def close(self) -> None:
        """Stop the worker threads."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # --- saving and loading --------------------------------------------------------------
    def card(self) -> dict[str, Any]:
        """The JSON description :meth:`save` writes beside the gate's weights."""
        if isinstance(self.gate, Stacking):
            combiner = {"kind": "stacking", **self.gate.to_dict()}
        else:
            combiner = self.gate.config()
        return {
            "format": FORMAT,
            "version": VERSION,
            "experts": [_expert_entry(e) for e in self.experts],
            "combiner": combiner,
            "calibration": None if self.calibration is None else self.calibration.to_dict(),
        }

    def save(self, path: str | Path, extra: dict[str, Any] | None = None) -> None:
        """Write ``PATH`` (.safetensors: gate weights) and ``PATH.json`` (experts, combiner)."""
        p = Path(path)
        if p.suffix != ".safetensors":
            raise ConfigError(f"ensemble file must end in .safetensors, got {p}")
        state = {} if isinstance(self.gate, Stacking) else self.gate.state_dict()
        state = {k: v.detach().cpu().contiguous() for k, v in state.items()}
        with atomic_path(p) as tmp:
            safetensors.torch.save_file(state or {"_empty": torch.zeros(0)}, str(tmp))
        card = {
            **self.card(),
            **(extra or {}),
            "sha256": hashlib.sha256(p.read_bytes()).hexdigest(),
        }
        write_json(p.with_suffix(".json"), card)

    @classmethod
    def load(
        cls, path: str | Path, experts: Sequence[Expert] | None = None, **kwargs: Any
    ) -> Ensemble:
        """Load an ensemble; experts are rebuilt from the registry unless given.

        Experts whose fingerprint differs from the one the combiner was trained with (another
        expert set, other weights) are refused with an error naming them.
        """
        p = Path(path)
        card = read_json(p.with_suffix(".json"))
        if card.get("format") != FORMAT or card.get("version") != VERSION:
            raise FormatError(f"not an {FORMAT} v{VERSION} file", p.with_suffix(".json"))
        entries = card["experts"]
        if experts is None:
            experts = [create(e["name"], weights=_weights_ref(e, p.parent)) for e in entries]
        got = [(e.name, e.fingerprint) for e in experts]
        want = [(e["name"], e["fingerprint"]) for e in entries]
        if got != want:
            diff = [
                f"{w[0]} {w[1][:12]} != {g[0]} {g[1][:12]}"
                for w, g in itertools.zip_longest(want, got, fillvalue=("-", "-"))
                if w != g
            ]
            raise WeightsError(f"{p}: the gate was trained for other experts: {'; '.join(diff)}")
        combiner = dict(card["combiner"])
        kind = combiner.pop("kind")
        if kind == "stacking":
            gate: Gate | Stacking = Stacking.from_dict(combiner)
        else:
            gate = create_gate(kind, **combiner)
            tensors = safetensors.torch.load_file(str(p))
            load_state(gate, {k: v for k, v in tensors.items() if k != "_empty"}, str(p))
        cal = card.get("calibration")
        return cls(
            experts, gate, None if cal is None else PlattCalibration.from_dict(cal), **kwargs
        )


def load_ensembles(paths: Sequence[str | Path]) -> list[Ensemble]:
    """Several ensemble files over the same experts, which are built once and checked against
    every file's fingerprints."""
    first = Ensemble.load(paths[0])
    return [first] + [Ensemble.load(p, experts=first.experts) for p in paths[1:]]


FORMAT = "ecnn-ensemble"
VERSION = 1
BUNDLED = WEIGHTS_DIR / "ensemble-sim-v2"
"""The bundled ensemble: one file per combiner, gates trained by a full ``ecnn demo`` run."""


def bundled(kind: str | None = None) -> Path:
    """The bundled ensemble folder, or the file of one combiner ``kind``."""
    path = BUNDLED if kind is None else BUNDLED / f"{kind}.safetensors"
    if not path.exists():
        raise WeightsError(f"no bundled ensemble at {path}; pass --ensemble FILE")
    return path


def _expert_entry(expert: Expert) -> dict[str, Any]:
    w = expert.weights
    return {
        "name": expert.name,
        "fingerprint": expert.fingerprint,
        "weights": None if w is None else w.tag,
        "weights_file": None if w is None else w.file.name,
        "weights_sha256": None if w is None else w.sha256,
    }


def _weights_ref(entry: dict[str, Any], folder: Path) -> str | Path | None:
    """Bundled tag when the package has it, else the weights file beside the ensemble."""
    if entry["weights"] is None:
        return None
    if entry["weights"] in bundled_weights(entry["name"]):
        return entry["weights"]
    local = folder / entry["weights_file"]
    if not local.is_file():
        raise WeightsError(
            f"weights {entry['weights']} of expert {entry['name']} are neither "
            f"bundled nor at {local}"
        )
    return local
