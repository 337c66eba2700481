"""The abstract dataset every loader implements, and its summary."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field

from ecnn.data.sample import Sample


@dataclass
class DatasetInfo:
    """What ``ecnn dataset info`` reports."""

    format: str
    samples: int
    positives: int
    negatives: int
    skipped_rectangles: int
    image_size: list[int] | None
    objects: int
    errors: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


class GraspDataset(ABC):
    """A sequence of :class:`Sample`, loaded lazily, one per index.

    Subclasses give ``ids`` (one stable string per sample), ``object_ids`` (for object-wise
    splits) and ``load``. Samples that fail to load are reported by :meth:`info`, not hidden.
    """

    format: str = "unknown"

    @property
    @abstractmethod
    def ids(self) -> list[str]:
        """One stable id per sample, in dataset order."""

    @property
    @abstractmethod
    def object_ids(self) -> list[str]:
        """The object each sample shows, in dataset order."""

    @abstractmethod
    def load(self, index: int) -> Sample:
        """Load sample ``index``; bad files raise a :class:`~ecnn.errors.DataError`."""

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> Sample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"sample {index} out of range for {len(self)} samples")
        return self.load(index % len(self))

    def __iter__(self) -> Iterator[Sample]:
        return (self[i] for i in range(len(self)))
