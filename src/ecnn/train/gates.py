"""Gate training: binary cross-entropy of the mixed expert qualities on labelled grasps,
experts frozen.

The CNN gates train with Adam under a cosine learning-rate schedule, with an optional
load-balancing term ``balance * (n * sum_i mean(g_i)^2 - 1)`` (0 when the batch's mean weight is
uniform; the mixture-of-experts literature's remedy for a gate that collapses onto one expert);
the constant gate (n numbers) is fitted to convergence by L-BFGS on all training grasps. Each
epoch logs how the validation weight spreads over the experts (mean weight, the share of
grasps each expert leads, mean entropy).

Expert opinions come only from the :class:`~ecnn.cache.ExpertCache`; the gate's own inputs (the
image, or a crop per grasp) are computed once from the scenes. The gate-train objects must be
disjoint from every expert's training objects (a gate trained on the experts' own training
scenes learns their over-fitting), and none may be in the reserved hold-out.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from ecnn.cache import ExpertCache
from ecnn.data import open_dataset
from ecnn.ensemble import Ensemble
from ecnn.errors import ConfigError
from ecnn.evaluate.metrics import accuracy
from ecnn.evaluate.usage import gate_usage
from ecnn.experts import Expert, create
from ecnn.experts.registry import DEFAULT_WEIGHTS
from ecnn.gating import GATES, Gate, combine
from ecnn.gating import create as create_gate
from ecnn.gating.calibration import PlattCalibration, Stacking
from ecnn.gating.inputs import gate_input
from ecnn.train.scenes import select_scenes

log = logging.getLogger(__name__)
KINDS = (*GATES, "stacking")


@dataclass
class GateTrainConfig:
    """Settings of ``ecnn train gate`` (see the command's help)."""

    kind: str
    data: str
    cache: str
    out: str
    experts: list[str] = field(default_factory=lambda: ["ggcnn", "ggcnn-rgb", "gqcnn", "grconvnet"])
    weights: str | None = DEFAULT_WEIGHTS
    calibrate: bool = False
    objects: str | None = None
    epochs: int = 40
    seed: int = 0
    lr: float = 3e-3
    batch_size: int = 128
    patience: int = 6
    val_fraction: float = 0.2
    size: int = 64
    mix: str = "linear"
    balance: float = 0.01
    command: str = ""


@dataclass
class GateData:
    """Expert qualities ``q (N, n)``, labels ``y (N,)``, the scene of each grasp, and the gate
    inputs ``x`` with ``rows``: grasp k's input is ``x[rows[k]]`` (one image per scene is kept
    for the image gate, one crop per grasp for the grasp-image gate)."""

    q: np.ndarray
    y: np.ndarray
    scene: np.ndarray
    x: torch.Tensor | None
    rows: np.ndarray

    def inputs(self, grasps: np.ndarray) -> torch.Tensor | None:
        """The gate inputs of the grasps at positions ``grasps``."""
        return None if self.x is None else self.x[self.rows[grasps]]


def check_disjoint(experts: list[Expert], objects: list[str]) -> None:
    """Refuse gate-train objects that an expert's model card says it trained or validated on."""
    for e in experts:
        card = e.weights.card if e.weights is not None else {}
        used = card.get("object_ids", {})
        shared = sorted(
            (set(used.get("train", [])) | set(used.get("validation", []))) & set(objects)
        )
        if shared:
            raise ConfigError(
                f"--data: gate-train objects {shared[:5]} were used to train expert "
                f"{e.name} ({len(shared)} shared); use disjoint objects"
            )


def collect(
    cache: ExpertCache,
    experts: list[Expert],
    indices: list[int],
    gate: Gate | None,
    calibration: PlattCalibration | None = None,
) -> GateData:
    """Gather the cached expert opinions, labels and gate inputs of the given scenes."""
    qs, ys, scenes, xs, rows = [], [], [], [], []
    fps = [e.fingerprint for e in experts]
    n_inputs = 0
    for i in tqdm(indices, desc="gate inputs", leave=False, disable=None):
        sample = cache.dataset[i]
        grasps, y = sample.labelled_grasps()
        if len(grasps) == 0:
            continue
        qs.append(cache.outputs(fps, sample.scene_id, grasps))
        ys.append(y)
        scenes.append(np.full(len(y), i))
        if gate is not None and gate.input_kind != "none":
            x = gate_input(gate, sample, grasps)
            xs.append(x)
            rows.append(n_inputs + (np.zeros(len(y), int) if len(x) == 1 else np.arange(len(y))))
            n_inputs += len(x)
    if not qs:
        raise ConfigError(
            f"--data {cache.manifest['dataset']['root']}: no labelled grasps in the selected scenes"
        )
    q = np.concatenate(qs).astype(np.float64)
    q = calibration(q) if calibration is not None else q
    y = np.concatenate(ys)
    return GateData(
        q,
        y,
        np.concatenate(scenes),
        torch.cat(xs) if xs else None,
        np.concatenate(rows) if rows else np.zeros(len(y), int),
    )


def _weights(gate: Gate, data: GateData, rows: np.ndarray) -> torch.Tensor:
    opinions = torch.from_numpy(data.q[rows]).float() if gate.sees_opinions else None
    return gate(data.inputs(rows), len(rows), opinions)


def _loss(gate: Gate, data: GateData, rows: np.ndarray, balance: float = 0.0) -> torch.Tensor:
    w = _weights(gate, data, rows)
    p = combine(w, torch.from_numpy(data.q[rows]).float(), gate.mix).clamp(1e-4, 1 - 1e-4)
    loss = torch.nn.functional.binary_cross_entropy(p, torch.from_numpy(data.y[rows]).float())
    if balance:
        loss = loss + balance * (gate.n_experts * (w.mean(dim=0) ** 2).sum() - 1.0)
    return loss


def _chunks(n: int) -> list[np.ndarray]:
    return np.array_split(np.arange(n), max(1, n // 1024))


def _predict(gate: Gate, data: GateData) -> tuple[np.ndarray, np.ndarray]:
    """Combined qualities ``(N,)`` and gate weights ``(N, n)`` of every grasp of ``data``."""
    gate.eval()
    ys, ws = [], []
    with torch.inference_mode():
        for rows in _chunks(len(data.y)):
            w = _weights(gate, data, rows)
            ys.append(combine(w, torch.from_numpy(data.q[rows]).float(), gate.mix))
            ws.append(w)
    return torch.cat(ys).double().numpy(), torch.cat(ws).double().numpy()


def _epoch_record(
    gate: Gate, val: GateData, names: list[str], epoch: int, train_loss: float
) -> dict[str, Any]:
    predicted, w = _predict(gate, val)
    p = torch.from_numpy(predicted).float().clamp(1e-4, 1 - 1e-4)  # the values _loss mixes
    y = torch.from_numpy(val.y).float()
    bce = torch.nn.functional.binary_cross_entropy
    val_loss = float(np.mean([bce(p[r], y[r]).item() for r in _chunks(len(val.y))]))
    usage = gate_usage([w], names)
    return {
        "epoch": epoch,
        "train_loss": train_loss,
        "val_loss": val_loss,
        "val_accuracy": accuracy(predicted, val.y),
        **{k: usage[k] for k in ("mean_weight", "top_share", "tied_share", "entropy")},
    }


def _fit_lbfgs(
    gate: Gate, train: GateData, val: GateData, names: list[str]
) -> list[dict[str, Any]]:
    """Full-batch L-BFGS to convergence (for gates with a few parameters)."""
    opt = torch.optim.LBFGS(
        gate.parameters(), lr=1.0, max_iter=500, tolerance_grad=1e-9, line_search_fn="strong_wolfe"
    )
    rows = np.arange(len(train.y))

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = _loss(gate, train, rows)
        loss.backward()
        return loss

    gate.train()
    opt.step(closure)
    with torch.no_grad():
        loss = float(_loss(gate, train, rows))
    return [_epoch_record(gate, val, names, 0, loss)]


def fit_gate(
    gate: Gate, train: GateData, val: GateData, config: GateTrainConfig
) -> list[dict[str, Any]]:
    """Fit ``gate`` (see the module docstring); the state of best validation loss is kept."""
    if not any(p.requires_grad for p in gate.parameters()):
        return []
    if gate.input_kind == "none":
        return _fit_lbfgs(gate, train, val, config.experts)
    history: list[dict[str, Any]] = []
    gen = torch.Generator().manual_seed(config.seed)
    opt = torch.optim.Adam(gate.parameters(), lr=config.lr, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(config.epochs, 1))
    best, best_state, waited = float("inf"), None, 0
    for epoch in tqdm(range(config.epochs), desc=f"train {gate.kind} gate", disable=None):
        gate.train()
        order = torch.randperm(len(train.y), generator=gen).numpy()
        losses = []
        for start in range(0, len(order), config.batch_size):
            opt.zero_grad()
            loss = _loss(gate, train, order[start : start + config.batch_size], config.balance)
            loss.backward()
            opt.step()
            losses.append(loss.item())
        schedule.step()
        record = _epoch_record(gate, val, config.experts, epoch, float(np.mean(losses)))
        record["lr"] = schedule.get_last_lr()[0]
        history.append(record)
        log.info("gate epoch %d: %s", epoch, record)
        if record["val_loss"] < best - 1e-5:
            best, waited = record["val_loss"], 0
            best_state = {k: v.detach().clone() for k, v in gate.state_dict().items()}
        else:
            waited += 1
            if waited >= config.patience:
                break
    if best_state is not None:
        gate.load_state_dict(best_state)
    return history


def train_gate(config: GateTrainConfig) -> dict[str, Any]:
    """Train one combiner from the cache and save it as an ensemble file; returns its card."""
    if config.kind not in KINDS:
        raise ConfigError(f"gate kind {config.kind!r} unknown; known: {', '.join(KINDS)}")
    torch.manual_seed(config.seed)
    dataset = open_dataset(config.data)
    cache = ExpertCache(config.cache, dataset)
    experts = [
        create(name, weights=None if config.weights in (None, "random") else config.weights)
        for name in config.experts
    ]
    train_idx, val_idx, objects = select_scenes(
        dataset, config.seed, config.val_fraction, config.objects
    )
    check_disjoint(experts, objects["train"] + objects["validation"])
    gate = (
        None
        if config.kind == "stacking"
        else create_gate(
            config.kind,
            len(experts),
            **({"size": config.size} if GATES[config.kind].input_kind != "none" else {}),
            **({"mix": config.mix} if config.kind != "average" else {}),
        )
    )
    train = collect(cache, experts, train_idx, gate)
    calibration = PlattCalibration.fit(train.q, train.y) if config.calibrate else None
    if calibration is not None:
        train.q = calibration(train.q)
    val = collect(cache, experts, val_idx, gate, calibration)
    spread = None
    if gate is None:
        combiner: Gate | Stacking = Stacking.fit(train.q, train.y)
        history: list[dict[str, Any]] = []
        predicted = combiner(val.q)
    else:
        history = fit_gate(gate, train, val, config)
        predicted, w = _predict(gate, val)
        combiner, spread = gate, gate_usage([w], config.experts)
    ensemble = Ensemble(experts, combiner, calibration)
    card = {
        "kind": ensemble.kind,
        "command": config.command,
        "seed": config.seed,
        "data": str(config.data),
        "objects": objects,
        "config": asdict(config),
        "grasps": {"train": len(train.y), "validation": len(val.y)},
        "validation": {
            "accuracy": accuracy(predicted, val.y),
            "epochs": len(history),
            "weights": spread,
            "experts": {n: accuracy(val.q[:, k], val.y) for k, n in enumerate(config.experts)},
        },
        "history": history,
    }
    ensemble.save(config.out, extra={"training": card})
    log.info(
        "saved %s ensemble to %s (validation accuracy %.3f)",
        ensemble.kind,
        config.out,
        card["validation"]["accuracy"],
    )
    return card
