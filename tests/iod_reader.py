"""A reader of IOD lines written from the format's description (G. D. Lewis 1998, clarified
2002; satobs.org/position/IODformat.html), not from the writer: the tests decode exports with it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

_UNIT_ARCSEC = {"1": 1.0, "2": 60.0, "3": 3600.0, "7": 3600.0}


def decode_iod(line: str) -> dict:
    """One IOD line's fields, by the description's columns (1-based: cols a-b = line[a-1:b])."""
    f = dict(object=line[0:5], intl=line[6:15], station=line[16:20], status=line[21],
             date=line[23:31], time=line[31:40].rstrip(), tunc=line[41:43], angle=line[44],
             epoch=line[45], ra=line[47:54], sign=line[54], dec=line[55:61], punc=line[62:64])
    digits = f["time"].ljust(9, "0")
    f["t"] = pd.Timestamp(f"{f['date'][:4]}-{f['date'][4:6]}-{f['date'][6:]}T{digits[:2]}:"
                          f"{digits[2:4]}:{digits[4:6]}.{digits[6:9]}", tz="UTC")
    mx = lambda s: int(s[0]) * 10.0 ** (int(s[1]) - 8) if s.strip() else np.nan  # noqa: E731
    f["time_unc_s"] = mx(f["tunc"])
    ra, dec = f["ra"], f["dec"]
    if f["angle"] == "1":  # HHMMSSs, DDMMSS
        f["ra_deg"] = 15 * (int(ra[:2]) + int(ra[2:4]) / 60 + int(ra[4:7]) / 10 / 3600)
        d = int(dec[:2]) + int(dec[2:4]) / 60 + int(dec[4:6]) / 3600
    elif f["angle"] in "23":  # HHMMmmm; DDMMmm (2) or DDdddd (3)
        f["ra_deg"] = 15 * (int(ra[:2]) + int(ra[2:7]) / 1000 / 60)
        d = (int(dec[:2]) + int(dec[2:6]) / 100 / 60 if f["angle"] == "2"
             else int(dec[:6]) / 1e4)
    else:
        raise AssertionError(f"angle format {f['angle']} not decoded here")
    f["dec_deg"] = -d if f["sign"] == "-" else d
    f["sigma_arcsec"] = mx(f["punc"]) * _UNIT_ARCSEC[f["angle"]]
    return f
