"""Writers of the field's exchange formats (issue 18): tables in, text out, nothing read or
written here (``pipelines/commands/export.py`` gathers the tables and writes the files).

- :mod:`.iod`: IOD lines (SeeSat-L; G. D. Lewis 1998), angle format 2, epoch 5 = J2000;
- :mod:`.tdm`: CCSDS Tracking Data Message 2.0 (CCSDS 503.0-B-2), KVN;
- :mod:`.oem`: CCSDS Orbit Ephemeris Message 2.0 (CCSDS 502.0-B-2), KVN;
- :mod:`.tle`: three-line element-set files (name line, then the two lines of an SGP4 set).
"""

from .iod import international_designator, iod_line, iod_lines, mx_code
from .kvn import ccsds_time
from .oem import oem_kvn
from .tdm import tdm_kvn
from .tle import tle_text

__all__ = ["iod_line", "iod_lines", "mx_code", "international_designator", "tdm_kvn",
           "oem_kvn", "tle_text", "ccsds_time"]
