"""Pairing: frames of the two stations matched by mid-exposure time (paper Sec. 2.2).

The GPS-triggered cameras of both stations expose together; a frame pairs with the other
station's frame whose mid-exposure is nearest, if within a tolerance. Every frame appears in
the output: paired, or unpaired / invalid with the reason, so nothing is silently dropped.

Its connections and Config come first; then the get-run-put wrapper: ``run_night`` gets every
frame's header through the StageIO, :func:`algorithms.pairing.pairs_table` (no I/O) pairs
them, and ``run_night`` puts the ``pairs`` table.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from algorithms.pairing import pair_frames, pairs_table
from schemas import FrameError

from .base import CannotRun, Connection, Stage, param, register_stage

__all__ = ["PairStage", "PairConfig", "pair_frames"]


@dataclass(frozen=True)
class PairConfig:
    tolerance_s: float = param(0.5, "largest mid-exposure difference of a pair [s]")


@register_stage
class PairStage(Stage):
    """Pairs the two stations' frames by mid-exposure time."""

    name = "pair"
    version = "2"
    needs_stereo = True  # left and right: on a one-station night the runner does not run it
    inputs = {
        "manifest": Connection("night_manifest", "which station is left and which right",
                               prerequisite=True),
        "frames": Connection("raw_frame", "headers only: station, mid-exposure, region"),
    }
    outputs = {"pairs": Connection("pairs", "pairs, and unpaired or invalid frames")}
    Config = PairConfig

    def run_night(self, io) -> None:
        manifest = io.manifest
        refs = io.refs("frames")
        _check_both_stations_have_frames(io, refs, (manifest.left.id, manifest.right.id))
        frames = [(ref.id, _header_or_why(io, ref)) for ref in refs]             # get
        table = pairs_table(frames, manifest, self.config.tolerance_s)          # run
        io.write("pairs", table)                                                # put


def _header_or_why(io, ref):
    """A raw frame's header, or why it cannot be read."""
    try:
        return io.read_header(ref)
    except FrameError as exc:
        return str(exc)


def _check_both_stations_have_frames(io, refs, stations: tuple[str, str]) -> None:
    """A station of the manifest without a single frame in the archive makes a night of one
    station: :class:`CannotRun`, saying what to give (not a pairs table of unpaired frames)."""
    have = {ref["station"] for ref in refs}
    none = [s for s in stations if s not in have]
    if not none:
        return
    raw = Path(io.refs("manifest")[0].path).parent / "raw"
    what = (f"frames of one station only ({(set(stations) - set(none)).pop()}; none in "
            f"{raw}/{none[0]}/)" if len(none) == 1 else f"no frames in {raw}/")
    raise CannotRun(f"night {io.night} has {what}; the stereo stages need frames of two "
                    "stations: merge the other station's archive (`skyrange merge ARCHIVE "
                    f"--night {io.night}`), or copy its frames there")
