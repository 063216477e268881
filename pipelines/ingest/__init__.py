"""Ingest: make a night from a folder of what observers bring.

Frames are found recursively: FITS written by skyrange's capture or any capture program, and
camera files (raw, JPEG, TIFF). Each is examined in full and every problem it has is listed (a
missing keyword, a value out of range, a time outside the night, an image calibrate cannot
use); a bad file is skipped with its reasons and the rest goes on. What a file lacks comes from
the station files (``--station``; :mod:`pipelines.frame_sources` says which keyword feeds
what). A frame that follows the raw frame contract is copied byte for byte, hash checked; any
other is written as a contract FITS (its pixels unchanged, its own header cards kept after the
contract's) with the original file kept beside it (``raw/<station>/original/``).

The night is built in a hidden staging folder and renamed into the archive only when it is
whole: the element sets and the catalog are validated before any frame is copied, and an ingest
that fails or is killed leaves no night behind (running the same command again starts over).

The manifest is derived from the frames: stations (the station files' cameras, the frames'
sites), regions (REGION keywords, else clustered pointing guesses), and a schedule of
non-overlapping windows, one per run of consecutive frames of one region. That schedule is
where a frame without REGION finds its region (:meth:`schemas.NightManifest.region_of`): the
raw bytes stay as they came.

Modules: :mod:`.candidates` (finding and examining files), :mod:`.checks` (across the night),
:mod:`.manifest` (regions, schedule, manifest), :mod:`.writing` (staging and writing),
:mod:`.folder` (:func:`ingest_folder`, composing them).
"""

from .candidates import CAMERA_SUFFIXES, FRAME_SUFFIXES
from .folder import IngestError, IngestResult, ingest_folder

__all__ = ["IngestError", "IngestResult", "ingest_folder", "FRAME_SUFFIXES", "CAMERA_SUFFIXES"]
