"""Diagnostic PNG cutouts of a differenced pair, for the night report (like Figs. 6, 11, 12).

Per candidate (or around any given point) a strip of four panels: the foreground (the frame
itself), the background (the other frame warped onto it and smoothed, eq. 15; Fig. 6c/d),
the pixels passing the difference rule (eq. 21, Fig. 11), and those left after the area
filter with the object's elongation axis drawn (Fig. 12). Panels are contrast-stretched to
the foreground's sky level and scaled up for viewing.

:func:`pair_cutouts` works on the results of :func:`algorithms.diffim.difference_pair` with
``keep_images=True``; :func:`write_pair_cutouts` reads a pair through a stage I/O, differences
it with a config and writes the PNGs into a folder (not an artifact of the stage: the report
calls it on the pairs it shows).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd

__all__ = ["cutout_strip", "pair_cutouts", "write_pair_cutouts"]


def _stretch(img: np.ndarray, lo: float, hi: float) -> np.ndarray:
    v = (np.asarray(img, np.float32) - lo) / max(hi - lo, 1e-6)
    return np.clip(v * 255.0, 0, 255).astype(np.uint8)


def _crop(img: np.ndarray, x0: int, y0: int, size: int) -> np.ndarray:
    h, w = img.shape[:2]
    out = np.zeros((size, size) + img.shape[2:], img.dtype)
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + size, w), min(y0 + size, h)
    if xa < xb and ya < yb:
        out[ya - y0:yb - y0, xa - x0:xb - x0] = img[ya:yb, xa:xb]
    return out


def _points_image(shape, pts) -> np.ndarray:
    img = np.zeros(shape, np.uint8)
    if pts is not None and len(pts[0]):
        img[pts[1], pts[0]] = 255
    return img


def cutout_strip(images: dict, x: float, y: float, *, size: int = 96, zoom: int = 3,
                 candidate: pd.Series | None = None) -> np.ndarray:
    """The four-panel BGR strip centred on (x, y) from one side's ``images``."""
    fg, bg = images["foreground"], images["background"]
    x0, y0 = int(round(x)) - size // 2, int(round(y)) - size // 2
    f = _crop(fg, x0, y0, size).astype(np.float32)
    b = _crop(bg, x0, y0, size).astype(np.float32)
    lo = float(np.median(f))
    hi = lo + max(float(np.percentile(f, 99.5)) - lo, 20.0)
    cand = _crop(_points_image(fg.shape, images.get("candidates")), x0, y0, size)
    kept = _crop(_points_image(fg.shape, images.get("kept")), x0, y0, size)
    panels = [_stretch(f, lo, hi), _stretch(b, lo, hi), cand, kept]
    big = [cv2.resize(p, (size * zoom, size * zoom), interpolation=cv2.INTER_NEAREST)
           for p in panels]
    big = [cv2.cvtColor(p, cv2.COLOR_GRAY2BGR) for p in big]
    if candidate is not None:
        p0 = ((candidate.x0_px - x0 + 0.5) * zoom, (candidate.y0_px - y0 + 0.5) * zoom)
        p1 = ((candidate.x1_px - x0 + 0.5) * zoom, (candidate.y1_px - y0 + 0.5) * zoom)
        cv2.line(big[3], tuple(int(round(v)) for v in p0), tuple(int(round(v)) for v in p1),
                 (0, 0, 255), 1, cv2.LINE_AA)
    sep = np.full((size * zoom, 4, 3), 128, np.uint8)
    return np.hstack([big[0], sep, big[1], sep, big[2], sep, big[3]])


def pair_cutouts(results: dict, candidates: pd.DataFrame, *, size: int = 96, zoom: int = 3,
                 extra_points: dict | None = None) -> dict[str, bytes]:
    """PNG bytes per cutout, named ``<side>-blob<id>.png`` (and ``<side>-point<k>.png`` for
    ``extra_points[side] = [(x, y), ...]``, e.g. a true or predicted satellite position)."""
    out = {}
    for side, res in results.items():
        if not res.images:
            raise ValueError("difference the pair with keep_images=True first")
        for c in candidates[candidates.side == side].itertuples(index=False):
            strip = cutout_strip(res.images, c.x_px, c.y_px, size=size, zoom=zoom,
                                 candidate=pd.Series(c._asdict()))
            ok, buf = cv2.imencode(".png", strip)
            if ok:
                out[f"{side}-blob{int(c.blob_id):03d}.png"] = buf.tobytes()
        for k, (x, y) in enumerate((extra_points or {}).get(side, [])):
            ok, buf = cv2.imencode(".png", cutout_strip(res.images, x, y, size=size,
                                                        zoom=zoom))
            if ok:
                out[f"{side}-point{k:03d}.png"] = buf.tobytes()
    return out


def write_pair_cutouts(io, pair_id: str, out_dir, config=None, *, size: int = 96,
                       zoom: int = 3, extra_points: dict | None = None) -> list[Path]:
    """Difference one pair again and write its cutouts as PNG files into ``out_dir``.

    ``io`` is a :class:`stages.base.StageIO` for the difference stage (in ``pipelines``:
    ``ArchiveIO(DifferenceStage(config), archive, night)``).
    """
    from algorithms.diffim import difference_pair

    from .stage import DifferenceStage

    stage = DifferenceStage(config)
    _, cands, results = difference_pair(stage.gather(io, pair_id), stage.config,
                                        keep_images=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in pair_cutouts(results, cands, size=size, zoom=zoom,
                                   extra_points=extra_points).items():
        path = out_dir / f"{pair_id}-{name}"
        path.write_bytes(data)
        paths.append(path)
    return paths
