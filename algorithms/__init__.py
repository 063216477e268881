"""The per-frame and per-pair algorithms, a layer below the stages (any stage may import them).

:mod:`.astrometry` (star matching and the rotation R of a frame, Sec. 4.3-4.5), :mod:`.diffim`
(difference imaging of a pair, Sec. 5, 8), :mod:`.stereo` (matching, triangulation and
identification of a pair's candidates, Sec. 6), :mod:`.catalog` (star catalogs, their region
queries and the reference stars of a night's regions, Sec. 4.2); :mod:`.params` (a parameter
with its doc).
Each stage's Config is defined here, next to the algorithm that reads it, and the stage
declares it. Imports point down only: pipelines -> stages -> algorithms -> geometry, schemas.
"""
