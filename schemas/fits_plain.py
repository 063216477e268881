"""A plain FITS frame read without astropy: its primary header's values and its pixels.

Every stage that plans a night reads every header, and calibrate and difference read every
frame's pixels: astropy takes ~3 ms a header and ~5 ms a full-size 8-bit frame, this reader
~0.1 and ~1 ms. It reads only the plain case (an uncompressed primary image; cards that are a
plain string, logical, integer or real; no scaling but the unsigned 16-bit convention) and
says None to anything else, which :mod:`.frames` then reads with astropy, as before.
"""

from __future__ import annotations

import os
import re

import numpy as np

from .errors import FrameError

__all__ = ["card_value", "check_length", "plain_cards", "plain_header", "plain_image"]

_INT = re.compile(r"[+-]?\d+\Z")
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([EeDd][+-]?\d+)?\Z")


def check_length(path: object, size: int, need: int) -> None:
    """A truncated file (a copy cut short, a disk that filled) still has a readable header:
    only its length tells."""
    if size < need:
        raise FrameError(path, f"truncated: the file has {size} bytes, its header announces "
                               f"{need}")


def card_value(text: str):
    """The value of a card's value field (after ``= ``), or raise ValueError for anything
    but a plain string, logical, integer or real (astropy then reads the file)."""
    field = text.lstrip(" ")
    if field.startswith("'"):
        i = 1
        while True:
            j = field.find("'", i)
            if j < 0:
                raise ValueError("unterminated string")
            if field[j + 1:j + 2] == "'":
                i = j + 2
                continue
            rest = field[j + 1:].strip(" ")
            if rest and not rest.startswith("/"):
                raise ValueError("text after a string")
            return field[1:j].replace("''", "'").rstrip(" ")
    token = field.split("/", 1)[0].strip(" ")
    if token in ("T", "F"):
        return token == "T"
    if _INT.match(token):
        return int(token)
    if _FLOAT.match(token):
        return float(token.replace("D", "E").replace("d", "e"))
    raise ValueError(f"value {token!r}")


def plain_cards(path: str | os.PathLike) -> tuple[dict, int] | None:
    """(the primary header's values, the byte offset of its data) of an uncompressed 2-D
    frame; None for anything else: a tile-compressed frame, long-string (CONTINUE) or
    HIERARCH cards, a value that is not a plain string, logical or number. A FrameError if
    the file is shorter than its header announces."""
    values: dict = {}
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        blocks = 0
        while True:
            block = fh.read(2880)
            if len(block) < 2880:
                return None
            blocks += 1
            try:
                text = block.decode("ascii")
            except UnicodeDecodeError:
                return None
            for k in range(0, 2880, 80):
                card = text[k:k + 80]
                key = card[:8].rstrip(" ")
                if key == "END":
                    break
                if key in ("CONTINUE", "HIERARCH"):
                    return None
                if card[8:10] != "= ":
                    continue  # COMMENT, HISTORY, blank
                try:
                    value = card_value(card[10:])
                except ValueError:
                    return None
                values.setdefault(key, value)
            else:
                if blocks > 64:
                    return None
                continue
            break
    if values.get("SIMPLE") is not True or values.get("NAXIS") != 2:
        return None
    try:
        need = (blocks * 2880 + abs(int(values["BITPIX"])) // 8 * int(values["NAXIS1"])
                * int(values["NAXIS2"]))
    except (KeyError, TypeError, ValueError):
        return None
    check_length(path, size, need)
    return values, blocks * 2880


def plain_header(path: str | os.PathLike) -> dict | None:
    """The primary header's values of an uncompressed frame (:func:`plain_cards`), or None."""
    cards = plain_cards(path)
    return None if cards is None else cards[0]


def _number(values: dict, key: str, default: float):
    value = values.get(key, default)
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def plain_image(path: str | os.PathLike, values: dict, offset: int) -> np.ndarray | None:
    """The image of a plain frame (``values``, ``offset`` from :func:`plain_cards`), in native
    byte order, as astropy gives it: BITPIX 8 as uint8, 16 with BZERO 32768 as uint16, -32 as
    float32; None for any other type or scaling (BSCALE, BZERO, BLANK) or a short read."""
    bitpix, width, height = values.get("BITPIX"), values.get("NAXIS1"), values.get("NAXIS2")
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        return None
    bzero, bscale = _number(values, "BZERO", 0), _number(values, "BSCALE", 1)
    if "BLANK" in values or bscale != 1 or bzero is None:
        return None
    kinds = {(8, 0): ">u1", (16, 32768): ">i2", (-32, 0): ">f4"}
    kind = kinds.get((bitpix, bzero)) if isinstance(bitpix, int) else None
    if kind is None:
        return None
    with open(path, "rb") as fh:
        fh.seek(offset)
        raw = np.fromfile(fh, dtype=kind, count=width * height)
    if raw.size != width * height:
        return None
    raw = raw.reshape(height, width)
    if bitpix == 16:  # the unsigned convention: value = stored + 32768
        return raw.view(">u2") ^ np.uint16(0x8000)
    return np.ascontiguousarray(raw, dtype=raw.dtype.newbyteorder("="))
