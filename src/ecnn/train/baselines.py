"""The strongest single-model baselines, fine-tuned on the gate-train labels.

A sceptical user, given the same labelled grasps the gates train on, would try one network
instead of an ensemble: the best expert (picked on the gates' validation objects) fine-tuned on
them, or the RGB-D network GR-ConvNet, which sees both modalities. Both start from their
bundled weights and train on the physics labels with early stopping on the same held-out
gate-train objects.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ecnn.experts import Expert, create
from ecnn.experts.registry import DEFAULT_WEIGHTS, resolve_weights
from ecnn.train.experts import TrainConfig, train_expert

RGBD_BASELINE = "grconvnet"
"""The one network that reads depth and RGB together."""


def baselines_to_finetune(best: str | None) -> list[str]:
    """The experts to fine-tune: the best expert (when known) and GR-ConvNet, once each."""
    return list(dict.fromkeys([n for n in (best, RGBD_BASELINE) if n is not None]))


def finetune(
    name: str,
    gate_data: Path,
    out: Path,
    epochs: int,
    seed: int,
    command: str,
    objects: str | None = None,
) -> tuple[Expert, dict[str, Any]]:
    """The bundled expert ``name`` fine-tuned on the gate-train grasps' physics labels (of the
    ``objects`` spec only, when given)."""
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
        objects=objects,
        init=str(resolve_weights(name, DEFAULT_WEIGHTS).file),
        command=command,
    )
    config.resume = Path(config.out).with_suffix(".ckpt").exists()
    card = train_expert(config)
    return create(name, weights=config.out), card
