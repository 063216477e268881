"""The image a FITS header announces (BITPIX / NAXISn / BZERO / BSCALE) and its conversion to
the raw frame contract's uint8, uint16 or float32, refused where it would change a value."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from schemas import FrameError

__all__ = ["ImageFormat", "image_format", "contract_image"]

_MIN_SIDE_PX = 16


@dataclass
class ImageFormat:
    """The data type and shape a FITS header announces, and how it reaches the contract."""

    dtype: str | None  # 'uint8', 'uint16', 'float32' as stored, else what it becomes
    shape: tuple[int, int] | None  # (rows, columns)
    conversion: str | None = None  # what contract_image will do, said in words
    problems: list[str] = field(default_factory=list)


def image_format(header: Mapping) -> ImageFormat:
    """What the header's BITPIX / NAXISn / BZERO / BSCALE make of the image."""
    g = header.get
    out = ImageFormat(None, None)
    try:
        naxis = int(g("ZNAXIS", g("NAXIS", 0)))
        axes = [int(g(f"ZNAXIS{i + 1}", g(f"NAXIS{i + 1}", 0))) for i in range(naxis)]
        bitpix = int(g("ZBITPIX", g("BITPIX", 0)))
        bzero, bscale = float(g("BZERO", 0.0)), float(g("BSCALE", 1.0))
    except (TypeError, ValueError) as exc:
        out.problems.append(f"image: unreadable NAXIS/BITPIX/BZERO/BSCALE ({exc})")
        return out
    if naxis == 3 and axes[2] == 1:
        axes = axes[:2]
        out.conversion = "a cube of one plane, taken as 2-D"
    elif naxis == 3:
        out.problems.append(f"image: a cube of {axes[2]} planes ({axes[0]} x {axes[1]}; colour "
                            "or a stack): give one plane, or the raw mosaic")
        return out
    if len(axes) != 2:
        out.problems.append(f"image: {naxis}-D data; a frame is a 2-D image")
        return out
    if min(axes) < _MIN_SIDE_PX or max(axes) > 65536:
        out.problems.append(f"image: {axes[0]} x {axes[1]} px is not a plausible frame "
                            f"(each side {_MIN_SIDE_PX} to 65536 px)")
        return out
    out.shape = (axes[1], axes[0])
    scaled = bscale != 1.0
    if bitpix == 8 and not scaled and bzero == 0:
        out.dtype = "uint8"
    elif bitpix == 16 and not scaled and bzero == 32768:
        out.dtype = "uint16"
    elif bitpix == -32 and not scaled and bzero == 0:
        out.dtype = "float32"
    elif bitpix in (16, 32) and not scaled and bzero in (0.0, 2.0 ** 31):
        out.dtype = "uint16"
        out.conversion = (f"{'signed' if bzero == 0 else 'unsigned'} {bitpix}-bit integers, "
                          "kept as uint16 (refused if a value is outside 0-65535)")
    elif bitpix in (8, 16, 32, -32, -64):
        out.dtype = "float32"
        out.conversion = (f"BITPIX {bitpix} (BZERO {bzero:g}, BSCALE {bscale:g}) kept as float32 "
                          "(refused if that would change a value)")
    else:
        out.problems.append(f"image: BITPIX {bitpix} is not supported (8, 16, 32, -32, -64)")
    return out


def contract_image(data: np.ndarray, fmt: ImageFormat, path: object) -> np.ndarray:
    """The image as the contract stores it (uint8, uint16 or float32), converted only where
    that changes no value; a FrameError says why otherwise."""
    data = np.asarray(data)
    if data.ndim == 3 and data.shape[0] == 1:
        data = data[0]
    if data.ndim != 2:
        raise FrameError(path, f"image must be 2-D, got shape {data.shape}")
    want = np.dtype(fmt.dtype or "float32")
    data = data.astype(data.dtype.newbyteorder("="), copy=False)
    if data.dtype == want:
        return np.ascontiguousarray(data)
    if want.kind == "u":
        if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
            raise FrameError(path, "image holds NaN or infinite values in integer data")
        lo, hi = (float(data.min()), float(data.max())) if data.size else (0.0, 0.0)
        info = np.iinfo(want)
        if lo < info.min or hi > info.max or (data.dtype.kind == "f"
                                              and np.any(data != np.round(data))):
            raise FrameError(path, f"image values {lo:g} to {hi:g} do not fit {want} without "
                                   f"loss: give the data as uint8, uint16 (BZERO 32768) or "
                                   "float32")
        return np.ascontiguousarray(data.astype(want))
    out = data.astype(np.float32)
    finite = np.isfinite(data)
    if not np.array_equal(out.astype(data.dtype)[finite], data[finite]):
        raise FrameError(path, f"image values of {data.dtype} are not all exact in float32: "
                               "give the data as uint8, uint16 (BZERO 32768) or float32")
    return np.ascontiguousarray(out)
