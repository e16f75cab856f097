"""EXR and PNG files. The only module that imports OpenImageIO.

Files are written atomically (:mod:`wpt.io.atomic`): to a temporary name in the destination
folder, read back and compared with the pixels meant (OpenImageIO does not report a write that a
full disk cut short), synced and moved into place, so no half-written file ever has its name.

Metadata values: ``str`` is stored as a string, ``int`` as an int attribute; everything else
(floats included: OpenImageIO would store them as float32, and it silently drops doubles) is
stored as its ``repr`` string. OpenImageIO drops empty strings, so do not rely on them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from wpt import limits
from wpt.errors import WptError
from wpt.io.atomic import write_atomic

_INT32 = (-(2**31), 2**31 - 1)


def _oiio():
    # lazy: OpenImageIO is a heavy import, needed only when an image is read or written
    import OpenImageIO as oiio

    return oiio


def _check_rgb(rgb: np.ndarray, path) -> np.ndarray:
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise WptError(f"{path}: image must have shape (H, W, 3) (got {a.shape})")
    return np.ascontiguousarray(a, dtype=np.float32)


def _write_image(tmp: Path, final: Path, pixels: np.ndarray, fmt, attributes: Mapping[str, Any]) -> None:
    oiio = _oiio()
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    for key, value in attributes.items():
        spec.attribute(key, value)
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise WptError(f"{final}: cannot create image writer ({oiio.geterror()})")
    try:
        if not out.open(str(tmp), spec):
            raise WptError(f"{final}: cannot open for writing ({out.geterror() or oiio.geterror()})")
        if not out.write_image(pixels):
            raise WptError(f"{final}: write failed ({out.geterror() or oiio.geterror()})")
    finally:
        if not out.close():
            raise WptError(f"{final}: write failed on close ({out.geterror() or oiio.geterror()})")


def _reads_back(tmp: Path, pixels: np.ndarray) -> bool:
    """Whether the image file ``tmp`` decodes to exactly ``pixels``."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(tmp))
    if inp is None:
        oiio.geterror()  # clear the message: the caller reports the failed write
        return False
    try:
        got = inp.read_image(oiio.FLOAT if pixels.dtype == np.float32 else oiio.UINT8)
    finally:
        inp.close()
    if got is None:
        return False
    got = np.asarray(got).reshape(pixels.shape)
    return bool(np.array_equal(got, pixels, equal_nan=pixels.dtype.kind == "f"))


def _write_checked(path: Path, pixels: np.ndarray, fmt, attributes: Mapping[str, Any]) -> None:
    write_atomic(path, lambda tmp: _write_image(tmp, path, pixels, fmt, attributes),
                 verify=lambda tmp: _reads_back(tmp, pixels))


def _metadata_value(key: str, value: Any):
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, np.integer)) and _INT32[0] <= int(value) <= _INT32[1]:
        return int(value)
    if isinstance(value, str):
        return value
    return repr(value)


def write_exr(path: str | os.PathLike, rgb: np.ndarray, metadata: Mapping[str, Any] | None = None) -> None:
    """Write a float32 RGB EXR (zip compression) with ``metadata`` attributes, atomically."""
    path = Path(path)
    pixels = _check_rgb(rgb, path)
    attrs: dict[str, Any] = {"compression": "zip"}
    for key, value in (metadata or {}).items():
        attrs[str(key)] = _metadata_value(str(key), value)
    _write_checked(path, pixels, _oiio().FLOAT, attrs)


def _open_image(oiio, path: Path):
    """An OpenImageIO ImageInput for ``path``, or a one-line WptError."""
    if not path.is_file():
        raise WptError(f"{path}: file not found")
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise WptError(f"{path}: cannot open image ({' '.join(oiio.geterror().split())})")
    return inp


def _read_pixels(oiio, inp, spec, path: Path):
    """All pixels as float32 (H, W, C) and the metadata dict of an open image, once its size is
    known to fit the caps and the memory (a huge file is refused before it is read)."""
    limits.check_render_size(int(spec.width), int(spec.height), f"{path}: image", memory=False)
    limits.check_memory(f"{path}: reading {spec.width}x{spec.height}",
                        int(spec.width) * int(spec.height) * max(int(spec.nchannels), 1) * 8)
    pixels = inp.read_image(oiio.FLOAT)
    if pixels is None:
        raise WptError(f"{path}: cannot read pixels ({inp.geterror() or oiio.geterror()})")
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    return pixels, {a.name: a.value for a in spec.extra_attribs}


def read_exr(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, Any]]:
    """Read an image as float32 (H, W, 3) RGB plus a dict of all its metadata attributes."""
    oiio = _oiio()
    path = Path(path)
    inp = _open_image(oiio, path)
    try:
        spec = inp.spec()
        pixels, meta = _read_pixels(oiio, inp, spec, path)
    finally:
        inp.close()
    if pixels.shape[2] < 3:
        raise WptError(f"{path}: expected 3 channels (got {pixels.shape[2]})")
    return np.ascontiguousarray(pixels[:, :, :3]), meta


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """Clamp to [0, 1] and apply the sRGB OETF; NaN maps to 0."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def to_srgb8(linear: np.ndarray) -> np.ndarray:
    """8-bit sRGB of a linear image (clamped, rounded to nearest)."""
    return np.round(srgb_encode(linear) * 255.0).astype(np.uint8)


def write_png_preview(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an 8-bit sRGB PNG preview of a linear RGB image (clamped to [0, 1]), atomically."""
    path = Path(path)
    pixels = np.ascontiguousarray(to_srgb8(_check_rgb(rgb, path)))
    _write_checked(path, pixels, _oiio().UINT8, {})


def read_rgb(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, Any]]:
    """Read the RGB of any image OpenImageIO reads (EXR half or float, PNG, ...) as float32
    (H, W, 3) plus its metadata, picking the channels strictly: the channels named R, G and B
    wherever they are, else the first three of a 3- or 4-channel (RGB/RGBA) image. Anything
    else (1 or 2 channels, 5 or more without R/G/B, deep images) is a WptError that says what
    the file holds."""
    oiio = _oiio()
    path = Path(path)
    inp = _open_image(oiio, path)
    try:
        spec = inp.spec()
        names = tuple(spec.channelnames)
        n = int(spec.nchannels)
        if spec.deep:
            raise WptError(f"{path}: deep images are not supported")
        if all(c in names for c in ("R", "G", "B")):
            picks = [names.index(c) for c in ("R", "G", "B")]
        elif n in (3, 4):
            picks = [0, 1, 2]
        else:
            shown = ", ".join(names) if names else "unnamed"
            raise WptError(f"{path}: {n} channel{'s' if n != 1 else ''} ({shown}); expected RGB or RGBA "
                           f"(channels R, G, B, or a 3- or 4-channel image)")
        pixels, meta = _read_pixels(oiio, inp, spec, path)
    finally:
        inp.close()
    return np.ascontiguousarray(pixels[:, :, picks]), meta


def write_png_rgb8(path: str | os.PathLike, pixels: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image (already display-encoded, e.g. a false-colour map) as an
    8-bit PNG, atomically."""
    path = Path(path)
    a = np.asarray(pixels)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or a.shape[0] == 0 or a.shape[1] == 0:
        raise WptError(f"{path}: PNG pixels must be uint8 of shape (H, W, 3) (got {a.dtype} {a.shape})")
    a = np.ascontiguousarray(a)
    _write_checked(path, a, _oiio().UINT8, {})
