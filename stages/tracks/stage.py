"""The ``tracks`` stage: link the night's detections into tracks (issue 18).

Reads the detections (with their ``t_obs`` and directions), the pairs (every pair of a region
in time order: one without a detection of a track is a missed pair) and, when present, the
night's element sets (only their catalog numbers, which the uncorrelated tracks' own numbers
skip). Writes ``tracks`` and ``track_detections``. Get, run
(:func:`algorithms.tracks.build_tracks`, no I/O), put.
"""

from __future__ import annotations

from algorithms.tracks import TracksConfig, build_tracks
from geometry import parse_tles

from ..base import Connection, Stage, register_stage

__all__ = ["TracksConfig", "TracksStage"]


@register_stage
class TracksStage(Stage):
    """Detections linked into tracks by their motion; catalog or own numbers."""

    name = "tracks"
    version = "1"
    needs_stereo = True
    inputs = {
        "detections": Connection("detections", "the stereo detections, with t_obs and "
                                               "directions"),
        "pairs": Connection("pairs", "every pair's region and time"),
        "tle": Connection("tle", "the night's element sets: their catalog numbers, which the "
                                 "uncorrelated tracks' numbers skip", prerequisite=True,
                          optional=True),
    }
    outputs = {
        "tracks": Connection("tracks", "one row per track"),
        "track_detections": Connection("track_detections", "the detections of each track"),
    }
    Config = TracksConfig

    def run_night(self, io) -> None:
        # get
        detections = io.read_one("detections").to_pandas()
        pairs = io.read_one("pairs").to_pandas()
        numbers = []
        if io.refs("tle"):
            tles = parse_tles(io.read_one("tle"), strict=False, errors=[])
            numbers = [t.satnum for t in tles]
        # run
        tracks, members = build_tracks(detections, pairs, numbers, self.config)
        # put
        io.write("tracks", tracks)
        io.write("track_detections", members)
