"""Reading ``torch.save`` files without running pickle code, within memory limits fixed first.

Two formats are read: torch's legacy one (five pickles in a row -- magic number, protocol
version, system info, the object, the storage keys -- then the raw storages, each after its
8-byte element count) and torch's zip one (``<prefix>/data.pkl`` plus one entry
``<prefix>/data/<key>`` per storage), both through
:class:`~ecnn.experts.torchpickle.RestrictedUnpickler`.

Nothing is allocated on the word of the file. The file is read once into memory (a caller
hashes those same bytes) and parsed twice. The first pass builds the object with shape-only
("meta") tensors while :class:`~ecnn.experts.torchpickle.Storages` checks every storage and
view; the storage sizes are checked against the data section or the zip entries' sizes (before
any decompression), and the caller's ``limit`` against the elements of all storages. Only then
does the second pass read the storages, each zip entry decompressed once.
"""

from __future__ import annotations

import io
import pickle
import struct
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from ecnn.errors import UnsafePickleError, WeightsError
from ecnn.experts.torchpickle import RestrictedUnpickler, Storages

MAGIC_NUMBER = 0x1950A86A20F9469CFC6C
PROTOCOL_VERSION = 1001

Limit = Callable[[Any], int]
"""Given the object of the first pass (meta tensors), the most elements its storages may hold."""


def _limit_elements(first: Storages, limit: Limit | None, obj: Any) -> None:
    first.check_overlaps()
    most = None if limit is None else limit(obj)
    if most is not None and first.elements > most:
        raise WeightsError(
            f"{first.source}: storages hold {first.elements} elements; the architecture "
            f"has at most {most}"
        )


def _read_legacy(data: bytes, source: Path, limit: Limit | None) -> Any:
    f = io.BytesIO(data)
    if RestrictedUnpickler(f, source).load() != MAGIC_NUMBER:
        raise WeightsError(f"{source}: not a torch weight file (no magic number)")
    version = RestrictedUnpickler(f, source).load()
    if version != PROTOCOL_VERSION:
        raise WeightsError(f"{source}: torch legacy protocol {version!r}, expected 1001")
    info = RestrictedUnpickler(f, source).load()
    if not isinstance(info, dict) or info.get("little_endian") is not True:
        raise WeightsError(f"{source}: only little-endian weight files are supported")
    start = f.tell()

    def fits(*_: Any) -> None:  # the sizes are checked against the data section below
        pass

    first = Storages(source, len(data), fits)
    obj = RestrictedUnpickler(f, source, first).load()
    keys = RestrictedUnpickler(f, source).load()
    if not isinstance(keys, list) or {str(k) for k in keys} != set(first.declared):
        raise WeightsError(f"{source}: the storage keys do not match the storages used")
    offsets, pos = {}, f.tell()
    for key in map(str, keys):
        root = first.declared[key]
        nbytes = root.numel * root.dtype.itemsize
        if len(data) < pos + 8 + nbytes or struct.unpack_from("<q", data, pos)[0] != root.numel:
            raise WeightsError(f"{source}: storage {key!r} is truncated or of the wrong size")
        offsets[key], pos = pos + 8, pos + 8 + nbytes
    _limit_elements(first, limit, obj)

    def load(key: str, dtype: torch.dtype, numel: int) -> torch.Tensor:
        raw = bytearray(memoryview(data)[offsets[key] : offsets[key] + numel * dtype.itemsize])
        return torch.frombuffer(raw, dtype=dtype) if raw else torch.zeros(0, dtype=dtype)

    f.seek(start)
    return RestrictedUnpickler(f, source, Storages(source, len(data), fits, load)).load()


def _read_zip(data: bytes, source: Path, limit: Limit | None) -> Any:
    z = zipfile.ZipFile(io.BytesIO(data))
    names = set(z.namelist())
    pkl = [n for n in names if n.endswith("/data.pkl") or n == "data.pkl"]
    if len(pkl) != 1:
        raise WeightsError(f"{source}: a zip weight file needs exactly one data.pkl")
    prefix = pkl[0][: -len("data.pkl")]

    def entry(name: str, nbytes: int | None = None) -> zipfile.ZipInfo:
        info = z.getinfo(name)
        if info.file_size > len(data) or nbytes not in (None, info.file_size):
            raise WeightsError(f"{source}: zip entry {name} claims {info.file_size} bytes")
        return info

    if f"{prefix}byteorder" in names and z.read(entry(f"{prefix}byteorder")) != b"little":
        raise WeightsError(f"{source}: only little-endian weight files are supported")
    pickled = z.read(entry(pkl[0]))

    def fits(key: str, dtype: torch.dtype, numel: int) -> None:
        if f"{prefix}data/{key}" not in names:
            raise WeightsError(f"{source}: storage {key!r} missing from the archive")
        entry(f"{prefix}data/{key}", numel * dtype.itemsize)

    def load(key: str, dtype: torch.dtype, numel: int) -> torch.Tensor:
        raw = bytearray(z.read(entry(f"{prefix}data/{key}", numel * dtype.itemsize)))
        return torch.frombuffer(raw, dtype=dtype) if raw else torch.zeros(0, dtype=dtype)

    first = Storages(source, len(data), fits)
    obj = RestrictedUnpickler(io.BytesIO(pickled), source, first).load()
    _limit_elements(first, limit, obj)
    second = Storages(source, len(data), fits, load)
    return RestrictedUnpickler(io.BytesIO(pickled), source, second).load()


def read_bytes(path: str | Path) -> bytes:
    """The bytes of a weight file, read once; an unreadable file raises WeightsError naming it."""
    source = Path(path)
    try:
        return source.read_bytes()
    except OSError as e:
        raise WeightsError(f"{source}: cannot read: {e.strerror or e}") from e


def parse_torch_pickle(data: bytes, source: str | Path, limit: Limit | None = None) -> Any:
    """The object in the bytes of a ``torch.save`` file (legacy or zip), no pickle code run.

    Modules come back as :class:`PickledModule`, tensors as CPU tensors. ``limit`` bounds the
    elements of all storages, given the first pass's object (see the module docstring). A name
    outside the allow-list raises :class:`UnsafePickleError`; a malformed file or a broken
    limit :class:`WeightsError` naming ``source``.
    """
    source = Path(source)
    try:
        if data[:4] == b"PK\x03\x04":
            return _read_zip(data, source, limit)
        return _read_legacy(data, source, limit)
    except (UnsafePickleError, WeightsError):
        raise
    except (zipfile.BadZipFile, zlib.error, NotImplementedError) as e:
        raise WeightsError(f"{source}: not a readable zip weight file: {e}") from e
    except (pickle.UnpicklingError, EOFError, struct.error, ValueError, TypeError) as e:
        raise WeightsError(f"{source}: not a readable torch weight file: {e}") from e
    except (KeyError, IndexError, AttributeError, OverflowError, MemoryError) as e:
        raise WeightsError(f"{source}: malformed torch weight file: {e!r}") from e
    except RuntimeError as e:
        raise WeightsError(f"{source}: inconsistent tensor in the weight file: {e}") from e


def read_torch_pickle(path: str | Path, limit: Limit | None = None) -> Any:
    """Read a ``torch.save`` file safely (see :func:`parse_torch_pickle`)."""
    return parse_torch_pickle(read_bytes(path), path, limit)
