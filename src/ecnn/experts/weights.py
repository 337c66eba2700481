"""A weight file with its model card: the record experts, the registry and training share."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import safetensors
import safetensors.torch
import torch

from ecnn.errors import WeightsError
from ecnn.fileio import read_json


@dataclass(frozen=True)
class Weights:
    """A weight file and its model card: ``tag``, ``file``, its ``sha256`` and ``card``."""

    tag: str
    file: Path
    sha256: str
    card: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_file(cls, path: str | Path, tag: str | None = None) -> Weights:
        """The record of a ``.safetensors`` file; its card is the ``.json`` beside it, if any."""
        p = Path(path)
        if not p.is_file():
            raise WeightsError(f"{p}: no such weights file")
        card_path = p.with_suffix(".json")
        card = read_json(card_path) if card_path.is_file() else {}
        if not isinstance(card, dict) or not isinstance(card.get("options", {}), dict):
            raise WeightsError(f"{card_path}: a model card is a JSON object with dict 'options'")
        if not isinstance(card.get("tag", ""), str):
            raise WeightsError(f"{card_path}: the card's tag is not a string")
        digest = hashlib.sha256(p.read_bytes()).hexdigest()
        if card.get("sha256") not in (None, digest):
            raise WeightsError(f"{p}: sha256 {digest} differs from its model card's")
        return cls(tag or card.get("tag") or p.stem, p, digest, card)

    def tensors(self) -> dict[str, torch.Tensor]:
        """The state dict stored in the file."""
        try:
            return safetensors.torch.load_file(str(self.file))
        except (OSError, safetensors.SafetensorError) as e:
            raise WeightsError(f"{self.file}: not a readable safetensors file: {e}") from e
