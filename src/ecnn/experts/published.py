"""Safe import of published whole-model pickles (the GR-ConvNet v3 Cornell weights).

The published file is ``torch.save(model)`` of ``inference.models.grconvnet3.GenerativeResnet``
in torch's legacy (non-zip) format: five pickles in a row (magic number, protocol version,
system info, the model, the storage keys) followed by the raw storages. A plain ``torch.load``
would import the original package and run whatever the pickle asks for. Here a restricted
unpickler resolves only an allow-list of names: tensor rebuild functions are our own, the
model and layer classes become inert placeholders that only collect their pickled state, and
every other name raises :class:`~ecnn.errors.UnsafePickleError` before anything is called.
Storages are read from the file by this module, never by torch's loader. Both the legacy
format and torch's zip format (``archive/data.pkl`` + ``archive/data/<key>``) are read.
"""

from __future__ import annotations

import collections
import hashlib
import io
import os
import pickle
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import torch

from ecnn.errors import UnsafePickleError, WeightsError

MAGIC_NUMBER = 0x1950A86A20F9469CFC6C
PROTOCOL_VERSION = 1001

STORAGE_DTYPES = {
    "FloatStorage": torch.float32,
    "DoubleStorage": torch.float64,
    "HalfStorage": torch.float16,
    "LongStorage": torch.int64,
    "IntStorage": torch.int32,
    "ByteStorage": torch.uint8,
    "BoolStorage": torch.bool,
}
"""The typed storages a weight file may hold, by their ``torch`` class name."""

MODULE_CLASSES = frozenset(
    {
        "inference.models.grconvnet3.GenerativeResnet",
        "inference.models.grconvnet3.ResidualBlock",
        "torch.nn.modules.conv.Conv2d",
        "torch.nn.modules.conv.ConvTranspose2d",
        "torch.nn.modules.batchnorm.BatchNorm2d",
        "torch.nn.modules.dropout.Dropout",
    }
)
"""Module classes of the published GR-ConvNet v3 model; each becomes a :class:`PickledModule`."""


class PickledModule:
    """Inert stand-in for a pickled ``nn.Module``: it only keeps the state the pickle gives.

    ``qualname`` is the original ``module.Class``; ``state`` the module's ``__dict__``
    (``_parameters``, ``_buffers``, ``_modules`` and hyperparameters such as ``p``).
    """

    qualname = ""

    def __init__(self) -> None:
        self.state: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        if not isinstance(state, dict):
            raise UnsafePickleError(f"{self.qualname}: module state is {type(state).__name__}")
        self.state = dict(state)

    def children(self) -> dict[str, PickledModule]:
        """Submodules by name."""
        return dict(self.state.get("_modules") or {})

    def tensors(self) -> dict[str, torch.Tensor]:
        """This module's own parameters and buffers by name (``None`` entries left out)."""
        own = {**(self.state.get("_parameters") or {}), **(self.state.get("_buffers") or {})}
        return {k: v for k, v in own.items() if v is not None}


@dataclass(frozen=True)
class _StorageType:
    dtype: torch.dtype


def _rebuild_tensor(
    storage: torch.Tensor,
    offset: int,
    size: tuple[int, ...],
    stride: tuple[int, ...],
    requires_grad: bool = False,
    backward_hooks: Any = None,
    metadata: Any = None,
) -> torch.Tensor:
    """A view on a storage (our stand-in for ``torch._utils._rebuild_tensor_v2``)."""
    if not isinstance(storage, torch.Tensor) or backward_hooks:
        raise UnsafePickleError("tensor rebuild with an unexpected storage or hooks")
    return torch.as_strided(storage, tuple(size), tuple(stride), int(offset))


def _rebuild_parameter(
    data: torch.Tensor, requires_grad: bool = True, backward_hooks: Any = None
) -> torch.Tensor:
    """The parameter's tensor (our stand-in for ``torch._utils._rebuild_parameter``)."""
    if not isinstance(data, torch.Tensor) or backward_hooks:
        raise UnsafePickleError("parameter rebuild with an unexpected tensor or hooks")
    return data


_FUNCTIONS = {
    "collections.OrderedDict": collections.OrderedDict,
    "builtins.set": set,
    "__builtin__.set": set,
    "torch._utils._rebuild_tensor_v2": _rebuild_tensor,
    "torch._utils._rebuild_parameter": _rebuild_parameter,
}


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the allow-list above; anything else is refused.

    Each instance makes its own placeholder classes, so a pickle cannot alter them for the next
    one. ``storage`` maps a storage key and its dtype and size to a flat tensor; it is called for
    each ``('storage', ...)`` persistent id.
    """

    def __init__(self, file: BinaryIO, storage: Any, source: Path):
        super().__init__(file)
        self._storage = storage
        self._source = source
        self._classes = {
            name: type(name.rsplit(".", 1)[1], (PickledModule,), {"qualname": name})
            for name in MODULE_CLASSES
        }

    def find_class(self, module: str, name: str) -> Any:
        qualname = f"{module}.{name}"
        if qualname in self._classes:
            return self._classes[qualname]
        if qualname in _FUNCTIONS:
            return _FUNCTIONS[qualname]
        if module == "torch" and name in STORAGE_DTYPES:
            return _StorageType(STORAGE_DTYPES[name])
        raise UnsafePickleError(
            f"{self._source}: the pickle asks for {qualname}, which is not allowed; "
            "nothing was executed"
        )

    def persistent_load(self, pid: Any) -> Any:
        if not isinstance(pid, tuple) or not pid:
            raise UnsafePickleError(f"{self._source}: malformed persistent id {pid!r}")
        kind = pid[0].decode("ascii") if isinstance(pid[0], bytes) else pid[0]
        if kind == "module" and len(pid) == 4 and isinstance(pid[1], type):
            if not issubclass(pid[1], PickledModule):
                raise UnsafePickleError(f"{self._source}: module id for {pid[1]!r}")
            return pid[1]
        if kind == "storage" and len(pid) in (5, 6) and isinstance(pid[1], _StorageType):
            key, numel = str(pid[2]), int(pid[4])
            base = self._storage(key, pid[1].dtype, numel)
            view = pid[5] if len(pid) == 6 else None
            if view is None:
                return base
            _, offset, size = view
            return base[int(offset) : int(offset) + int(size)]
        raise UnsafePickleError(f"{self._source}: persistent id {pid[:1]!r} is not allowed")


def _load_one(file: BinaryIO, source: Path, storage: Any = None) -> Any:
    def no_storage(*_: Any) -> None:
        raise UnsafePickleError(f"{source}: a storage where none is expected")

    return RestrictedUnpickler(file, storage or no_storage, source).load()


def _read_legacy(f: BinaryIO, source: Path) -> Any:
    if _load_one(f, source) != MAGIC_NUMBER:
        raise WeightsError(f"{source}: not a torch weight file (no magic number)")
    version = _load_one(f, source)
    if version != PROTOCOL_VERSION:
        raise WeightsError(f"{source}: torch legacy protocol {version!r}, expected 1001")
    info = _load_one(f, source)
    if not isinstance(info, dict) or not info.get("little_endian", False):
        raise WeightsError(f"{source}: only little-endian weight files are supported")
    storages: dict[str, torch.Tensor] = {}
    file_size = os.fstat(f.fileno()).st_size

    def storage(key: str, dtype: torch.dtype, numel: int) -> torch.Tensor:
        if key not in storages:
            if not 0 <= numel * torch.empty(0, dtype=dtype).element_size() <= file_size:
                raise WeightsError(f"{source}: storage {key!r} is larger than the file")
            storages[key] = torch.zeros(numel, dtype=dtype)
        return storages[key]

    result = _load_one(f, source, storage)
    keys = _load_one(f, source)
    for key in keys:
        if key not in storages:
            raise WeightsError(f"{source}: storage {key!r} is listed but never used")
        base = storages[key]
        (numel,) = struct.unpack("<q", f.read(8))
        nbytes = numel * base.element_size()
        data = f.read(nbytes)
        if numel != base.numel() or len(data) != nbytes:
            raise WeightsError(f"{source}: storage {key!r} is truncated or of the wrong size")
        base.copy_(torch.frombuffer(bytearray(data), dtype=base.dtype))
    return result


def _read_zip(z: zipfile.ZipFile, source: Path) -> Any:
    pkl = [n for n in z.namelist() if n.endswith("/data.pkl") or n == "data.pkl"]
    if len(pkl) != 1:
        raise WeightsError(f"{source}: a zip weight file needs exactly one data.pkl")
    prefix = pkl[0][: -len("data.pkl")]
    if f"{prefix}byteorder" in z.namelist() and z.read(f"{prefix}byteorder") != b"little":
        raise WeightsError(f"{source}: only little-endian weight files are supported")

    def storage(key: str, dtype: torch.dtype, numel: int) -> torch.Tensor:
        try:
            data = z.read(f"{prefix}data/{key}")
        except KeyError as e:
            raise WeightsError(f"{source}: storage {key!r} missing from the archive") from e
        itemsize = torch.empty(0, dtype=dtype).element_size()
        if len(data) != numel * itemsize:
            raise WeightsError(f"{source}: storage {key!r} has the wrong size")
        return (
            torch.frombuffer(bytearray(data), dtype=dtype) if data else torch.zeros(0, dtype=dtype)
        )

    return _load_one(io.BytesIO(z.read(pkl[0])), source, storage)


def read_torch_pickle(path: str | Path) -> Any:
    """Read a ``torch.save`` file (legacy or zip) without running pickle code.

    Modules come back as :class:`PickledModule`, tensors as CPU tensors. A name outside the
    allow-list raises :class:`UnsafePickleError`; a malformed file :class:`WeightsError`.
    """
    source = Path(path)
    try:
        if zipfile.is_zipfile(source):
            with zipfile.ZipFile(source) as z:
                return _read_zip(z, source)
        with source.open("rb") as f:
            return _read_legacy(f, source)
    except (UnsafePickleError, WeightsError):
        raise
    except OSError as e:
        raise WeightsError(f"{source}: cannot read: {e.strerror or e}") from e
    except (pickle.UnpicklingError, EOFError, struct.error, ValueError, TypeError) as e:
        raise WeightsError(f"{source}: not a readable torch weight file: {e}") from e
    except RuntimeError as e:
        raise WeightsError(f"{source}: inconsistent tensor in the weight file: {e}") from e


def state_dict(module: PickledModule, prefix: str = "") -> dict[str, torch.Tensor]:
    """The ``nn.Module.state_dict()`` the pickled module would have (keys as torch names them)."""
    out = {prefix + k: v.clone() for k, v in module.tensors().items()}
    for name, child in module.children().items():
        if not isinstance(child, PickledModule):
            raise WeightsError(f"submodule {prefix + name!r} is {type(child).__name__}")
        out.update(state_dict(child, f"{prefix}{name}."))
    return out


@dataclass(frozen=True)
class PublishedGRConvNet:
    """The published GR-ConvNet v3 read from its pickle: weights, hyperparameters, provenance."""

    state_dict: dict[str, torch.Tensor]
    in_channels: int
    channels: int
    dropout: float
    sha256: str
    source: str

    def hyperparameters(self) -> dict[str, Any]:
        """Keyword arguments of :class:`ecnn.experts.grconvnet.GRConvNet`."""
        return {"in_channels": self.in_channels, "channels": self.channels, "dropout": self.dropout}


def read_grconvnet(path: str | Path) -> PublishedGRConvNet:
    """Read the published GR-ConvNet v3 pickle safely (see the module docstring)."""
    source = Path(path)
    model = read_torch_pickle(source)
    if not isinstance(model, PickledModule) or not model.qualname.endswith("GenerativeResnet"):
        found = getattr(model, "qualname", type(model).__name__)
        raise WeightsError(f"{source}: holds {found}, not a GR-ConvNet GenerativeResnet")
    parts = model.children()
    try:
        conv1 = parts["conv1"].state
        uses_dropout = bool(model.state.get("dropout", False))
        p = float(parts["dropout_pos"].state["p"]) if uses_dropout else 0.0
        in_channels, channels = int(conv1["in_channels"]), int(conv1["out_channels"])
    except (KeyError, AttributeError, TypeError, ValueError) as e:
        raise WeightsError(f"{source}: the model lacks GR-ConvNet v3's layers ({e})") from e
    return PublishedGRConvNet(
        state_dict=state_dict(model),
        in_channels=in_channels,
        channels=channels,
        dropout=p,
        sha256=hashlib.sha256(source.read_bytes()).hexdigest(),
        source=source.name,
    )


def load_grconvnet(path: str | Path) -> torch.nn.Module:
    """Our GR-ConvNet v3 with the published weights (strict), in eval mode.

    ``forward`` maps a ``(B, 4, 224, 224)`` tensor (depth, then RGB) to ``(pos, cos, sin, width)``.
    """
    from ecnn.experts.grconvnet import GRConvNet
    from ecnn.experts.registry import load_state

    published = read_grconvnet(path)
    net = GRConvNet(**published.hyperparameters())
    load_state(net, published.state_dict, str(path))
    return net.eval()
