"""Training checkpoints as one safetensors file (never pickle).

A checkpoint holds the model, optimizer and best-model tensors, with the rest of the training
state (epoch, history, optimizer hyperparameters) as JSON in the safetensors metadata. One file
written atomically means a checkpoint is either the old one or the new one, never a mix.
Finished models are written by :func:`ecnn.experts.registry.save_weights` (weights + card).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save as save_safetensors

from ecnn.errors import WeightsError
from ecnn.fileio import write_bytes

CHECKPOINT_FORMAT = "ecnn-checkpoint"


def _contiguous(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous() for k, v in tensors.items()}


def _read_safetensors(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: f.get_tensor(k) for k in f.keys()}, f.metadata() or {}  # noqa: SIM118
    except OSError as e:
        raise WeightsError(f"{path}: cannot read: {e.strerror or e}") from e
    except (SafetensorError, ValueError) as e:
        raise WeightsError(f"{path}: not a safetensors file: {e}") from e


def _flatten_optimizer(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors, scalars = {}, {}
    for pid, entry in state["state"].items():
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optimizer/{pid}/{name}"] = value
            else:
                scalars[f"{pid}/{name}"] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> dict[str, Any]:
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        _, pid, name = key.split("/", 2)
        state.setdefault(int(pid), {})[name] = value
    for key, value in meta["scalars"].items():
        pid, name = key.split("/", 1)
        state.setdefault(int(pid), {})[name] = value
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(
    path: str | Path,
    model: dict[str, torch.Tensor],
    optimizer: dict[str, Any],
    state: dict[str, Any],
    best: dict[str, torch.Tensor] | None = None,
) -> None:
    """Write a training checkpoint atomically (model, optimizer, best model, JSON state)."""
    opt_tensors, opt_meta = _flatten_optimizer(optimizer)
    tensors = {f"model/{k}": v for k, v in model.items()}
    tensors.update(opt_tensors)
    tensors.update({f"best/{k}": v for k, v in (best or {}).items()})
    metadata = {
        "format": CHECKPOINT_FORMAT,
        "state": json.dumps(state),
        "optimizer": json.dumps(opt_meta),
    }
    write_bytes(path, save_safetensors(_contiguous(tensors), metadata=metadata))


def load_checkpoint(
    path: str | Path,
) -> tuple[dict[str, torch.Tensor], dict[str, Any], dict[str, Any], dict[str, torch.Tensor]]:
    """``(model, optimizer, state, best)`` as given to :func:`save_checkpoint`."""
    p = Path(path)
    tensors, metadata = _read_safetensors(p)
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise WeightsError(f"{p}: not an ecnn training checkpoint")

    def part(prefix: str) -> dict[str, torch.Tensor]:
        return {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}

    optimizer = _unflatten_optimizer(
        {k: v for k, v in tensors.items() if k.startswith("optimizer/")},
        json.loads(metadata["optimizer"]),
    )
    return part("model/"), optimizer, json.loads(metadata["state"]), part("best/")
