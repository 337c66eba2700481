"""Reading and writing the image files of grasp datasets (RGB PNG, float32 depth TIFF, masks).

Reads go through Pillow, which decodes the LZW-compressed TIFFs of Jacquard without extra codecs.
Writes are deterministic (no timestamps or software tags: same array, same bytes) and atomic.
"""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np
import tifffile
from PIL import Image, UnidentifiedImageError

from ecnn.errors import ImageError
from ecnn.fileio import write_bytes

MAX_DEPTH_M = 100.0
"""Depth above this many metres is taken for millimetres or garbage and refused."""
MAX_PIXELS = 2**26
"""Images of more pixels (64 Mpx; Jacquard's are 1 Mpx) are refused before they are decoded."""


def _open(path: Path) -> Image.Image:
    if not path.is_file():
        raise ImageError("file not found", path)
    try:
        image = Image.open(path)
        if image.width * image.height > MAX_PIXELS:
            raise ImageError(f"{image.width}x{image.height} pixels is more than {MAX_PIXELS}", path)
        image.load()
    except (
        OSError,
        UnidentifiedImageError,
        ValueError,
        SyntaxError,
        EOFError,
        Image.DecompressionBombError,
    ) as e:
        raise ImageError(f"cannot read image: {e}", path) from e
    return image


def read_rgb(path: str | Path) -> np.ndarray:
    """An 8-bit RGB image as ``(H, W, 3)`` uint8; any other channel count raises ImageError."""
    p = Path(path)
    image = _open(p)
    if image.mode != "RGB":
        raise ImageError(
            f"expected an 8-bit RGB image (3 channels), got mode {image.mode!r} "
            f"with {len(image.getbands())} channel(s)",
            p,
        )
    return np.asarray(image, dtype=np.uint8).copy()


def read_mask(path: str | Path) -> np.ndarray:
    """A one-channel mask image as ``(H, W)`` bool (non-zero = object)."""
    p = Path(path)
    image = _open(p)
    if len(image.getbands()) != 1:
        raise ImageError(f"a mask must have 1 channel, got {len(image.getbands())}", p)
    return np.asarray(image) > 0


def read_depth(path: str | Path) -> np.ndarray:
    """A one-channel floating-point depth TIFF in metres as ``(H, W)`` float32.

    Values are returned as stored (holes included); callers check or fill them.
    """
    p = Path(path)
    image = _open(p)
    if not image.mode.startswith("F"):
        raise ImageError(f"depth must be a 1-channel float32 image, got mode {image.mode!r}", p)
    depth = np.asarray(image, dtype=np.float32).copy()
    finite = depth[np.isfinite(depth)]
    if finite.size and finite.max() > MAX_DEPTH_M:
        raise ImageError(
            f"depth reaches {finite.max():.1f}, more than {MAX_DEPTH_M:.0f} m: not metres?", p
        )
    return depth


def fill_holes(depth: np.ndarray, holes: np.ndarray) -> np.ndarray:
    """Fill the ``holes`` (bool mask) of a depth map by inpainting (as GG-CNN does).

    Raises ImageError when there is nothing valid to fill from.
    """
    if not holes.any():
        return depth.astype(np.float32)
    if holes.all():
        raise ImageError("depth has no valid pixel to fill holes from")
    valid = np.where(holes, 0.0, depth).astype(np.float32)
    scale = float(np.abs(valid).max())
    padded = cv2.copyMakeBorder(valid / scale, 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    mask = cv2.copyMakeBorder(holes.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    filled = cv2.inpaint(padded, mask, 1, cv2.INPAINT_NS)[1:-1, 1:-1] * scale
    return np.where(holes, filled, depth).astype(np.float32)


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG encoding of an ``(H, W, 3)`` uint8 RGB image, without metadata."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ImageError(f"cannot encode an image of shape {rgb.shape} as PNG")
    return buf.tobytes()


def tiff_bytes(depth: np.ndarray) -> bytes:
    """Uncompressed float32 TIFF encoding of an ``(H, W)`` depth map, without timestamps."""
    buf = io.BytesIO()
    tifffile.imwrite(
        buf, np.ascontiguousarray(depth, dtype=np.float32), metadata=None, software=False
    )
    return buf.getvalue()


def write_png(path: str | Path, rgb: np.ndarray) -> None:
    """Write an RGB PNG atomically and deterministically."""
    write_bytes(path, png_bytes(rgb))


def write_depth_tiff(path: str | Path, depth: np.ndarray) -> None:
    """Write a float32 depth TIFF atomically and deterministically."""
    write_bytes(path, tiff_bytes(depth))
