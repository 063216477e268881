"""Blind solve: which part of the sky a frame shows, with no pointing guess (issue 15).

When a frame's RA/DEC guess is degrees off or absent and its focal length is known only to a
few per cent (lens data), the frame is located by geometric hashing of star patterns, the
idea of astrometry.net (Lang et al. 2010, AJ 139, 1782) and tetra3 (Pettersson, ESA),
written here from their published descriptions:

* an index (:func:`build_index`), made once per catalog and field size and kept in a cache
  (:meth:`PatternIndex.save` / :meth:`PatternIndex.load`), holds the brightest few stars of
  every sky cell and the compact 4-star patterns ("quads") among them, under a code that
  does not change with the pattern's position, rotation, scale or mirror image;
* :func:`solve_blind` forms quads from the frame's brightest sources, brightest first, looks
  their codes up, and checks each matching catalog quad by projecting the index stars
  around the pointing it implies into the frame and counting the sources found there; the
  first pointing whose count is beyond chance (false-alarm odds under 1e-9) is refined on all
  its matched stars and returned.

The index
---------
Sky cells: an equal-angle cube map on unit vectors (no trouble at the poles or at RA 0/360)
with cells half the field's short side. Per cell the ``verify_per_cell`` brightest stars
verify matches and the ``pattern_per_cell`` brightest without a close neighbour (a double
star is one blob in the frame) make patterns, whatever the catalog's depth: a sparse cell
takes fainter stars. A quad's longest side AB lies between ``quad_min_frac`` and
``quad_max_frac`` of the field's short side, its C and D inside the circle on AB and among
the ``quad_members`` brightest stars there (a cap that keeps an all-sky index to a few
million quads: 5.7 million, 128 MB, for 480,000 stars to mag 10 and the paper's 1.7 x 1.1
deg field).

The pattern code
----------------
The four stars are projected (gnomonic) onto the plane tangent to the sky at their mean
direction; A, B are the two farthest apart, and the similarity taking A to 0 and B to 1 puts
C, D at complex ``zC``, ``zD``. The code is ``(Re zC, Im zC, Re zD, Im zD)``, made unique by
three choices: A and B are swapped if ``Re(zC + zD) > 1``, the quad is mirrored
(``z -> conj z``) if ``Im(zC + zD) < 0``, and C and D are swapped if ``Re zC > Re zD``.
Ratios of the quad's own geometry, the code is blind to the focal length, the roll and the
parity: **both parities** are found, and a mirror-reversed camera is told by the sign of the
fitted rotation's determinant. A frame quad near one of the three boundaries is looked up
under each choice it might fall on. Codes are quantised into cells of ``code_tol`` and kept
sorted by cell key, so a lookup is a few binary searches; the codes of the hits are then
recomputed from the star vectors and compared exactly. The quad's angular size gives the
focal length of a match; only matches within the focal tolerance are checked further.

Using it (the caller: calibration)
----------------------------------
1. Once per catalog (a night's catalog or the all-sky default) and field size: compute
   :func:`index_key` of the catalog arrays and parameters; if the archive's cache holds
   ``<key>.npz``, :meth:`PatternIndex.load` it, else :func:`build_index` and
   :meth:`PatternIndex.save` it there. Pass the catalog's stars to a depth that gives a
   few stars per sky cell everywhere (G 10-11 for the paper's field; deeper does no harm),
   *whatever* magnitude range the refinement uses.
2. Per frame whose pointing guess failed or is absent: extract the brightest star-like
   sources (N x 2, brightest first, 0-based (x = column, y = row), say the 60 brightest),
   call :func:`solve_blind` with the header's focal length and its tolerance.
3. A :class:`BlindSolution` is the frame's ICRS TAN pointing: centre, roll, focal length,
   parity (:func:`solution_wcs`, :func:`solution_rotation`), and which sources matched
   which catalog rows. It is good to a few pixels: aberration (up to 20", ~8 px at the
   paper's scale) and lens distortion are ignored. Turn it into an apparent ITRS rotation
   through the rigorous chain and refine it on the reference stars like any search result.

Failure modes: ``None`` when no pattern verified, because the frame shows too few of the
index's stars (clouds, a sparse field of a shallow catalog: with 480,000 stars to mag 10,
about 2 % of fields with 20 % of their stars lost), the focal length lies outside the
tolerance, or the time budget is spent. ValueError when the frame's field is far from the
index's (its short side outside 0.6-1.6 times the index's): build an index for it. A wrong
solution needs its chance matches to beat odds of 1e-9; none was seen in the tests (900
frames solved, 60 of false sources or of a sky the index does not hold).

Conventions: pixels 0-based (x = column, y = row); the image centre ``((W-1)/2, (H-1)/2)``
is the tangent point. The camera model is DESIGN's ``c = R u``, ``x = xc + f cx/cz``, with
``u`` an ICRS direction. ``roll_deg`` is the position angle (from north through east) of
the image's +y axis (increasing row) at the centre; the CD matrix of :func:`solution_wcs` is
``s [[p cos r, sin r], [-p sin r, cos r]]`` with ``s = (180/pi)/f`` deg/px, ``r`` the roll
and ``p = -1`` for a mirrored frame (det R = -1), else +1: for an unmirrored frame at roll
0, +y points north and +x east. At a pole, RA and the position angle are taken with
RA = 0.

Modules: :mod:`.codes` (the quad code), :mod:`.index` (:class:`PatternIndex`, its parameters
and key), :mod:`.build` (:func:`build_index`), :mod:`.solution` (:class:`BlindSolution` and
its rotation and WCS), :mod:`.verify` (checking a candidate pointing on a frame),
:mod:`.solve` (:func:`solve_blind`), :mod:`.sphere` (small unit-vector geometry).
"""

from __future__ import annotations

from .build import build_index
from .index import DEFAULTS, FORMAT_VERSION, PatternIndex, index_key
from .solution import BlindSolution, solution_rotation, solution_wcs
from .solve import solve_blind

__all__ = ["DEFAULTS", "FORMAT_VERSION", "BlindSolution", "PatternIndex", "build_index",
           "index_key", "solution_rotation", "solution_wcs", "solve_blind"]
