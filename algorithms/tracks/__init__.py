"""Tracks: detections of one object over one pass, linked by their motion (issue 18).

:func:`.link.link_region` links a region's detections pair after pair (predicted direction
and range, one-to-one assignment); :func:`.tables.build_tracks` does it for every region of
a night and makes the ``tracks`` and ``track_detections`` tables, with each track's catalog
object (from its detections' identifications) or its own number.
"""

from .config import TracksConfig
from .link import link_region
from .tables import build_tracks

__all__ = ["TracksConfig", "build_tracks", "link_region"]
