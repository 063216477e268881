"""Merging a station's archive into the night (each laptop captures its own).

``merge_night(src, dest, night)`` copies the night data of ``src`` into ``dest``: the raw frames,
the cameras' originals, the capture logs (kept per station, as captured), the night's element
sets and star catalog and cached catalog answers; the two manifests are combined (the stations
of both, the regions and the schedule of both). Every file is verified before it counts:

* a raw frame must read as the raw frame contract, with the STATION and FRAMEID of its path;
* an original must have the sha256 its frame recorded (ORIGSHA);
* every copy is hashed again after it is written and must match the source's sha256;
* every frame the station's capture log says was captured must be there.

A file already in ``dest`` with the same bytes is ``identical``; with other bytes it is a
``conflict`` and is never overwritten (the one exception: a capture log whose rows in ``dest``
are the first rows of the source's, i.e. the station captured on after an earlier merge, is
``extended``: nothing it held is lost). Stage outputs of the source are ``skipped``: `skyrange
run` makes them for the merged night. Each merge appends its rows to the night's
``merge_log`` and returns a :class:`MergeReport`.

Symbolic links in the source night are never followed, wherever they point (a station's
archive is data, and a link to ``/etc/passwd`` must not be copied in): each is ``skipped`` and
listed, as is anything that is not a regular file. A merge is *partial* by design when some
files fail (conflict, invalid, missing): every file that verifies is copied (atomically; nothing
in ``dest`` is overwritten), the others are listed, and the output says the merge is partial;
once they are resolved, merging again copies the rest (what is already there is
``identical``) and completes it. Merges take the destination night's writer lock
(:func:`pipelines.locks.night_lock`).
"""
from .manifests import combine_manifests
from .night import merge_night
from .report import BAD, MergeEntry, MergeReport

__all__ = ["MergeEntry", "MergeReport", "merge_night", "combine_manifests", "BAD"]
