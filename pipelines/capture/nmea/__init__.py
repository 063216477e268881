"""NMEA 0183: a resynchronising line reader and parsers for RMC, GGA, GNS and ZDA. Pure: bytes
in, values out.

A sentence is ``$<talker><type>,<fields>*<checksum>\\r\\n``; the checksum is the XOR of the
characters between ``$`` and ``*``, as two hex digits. Talkers GP (GPS), GL (GLONASS), GN
(combined), GA (Galileo), GB/BD (BeiDou), GQ/QZ (QZSS), GI (NavIC) and IN (integrated
navigation, e.g. Humminbird) are accepted. Proprietary sentences (``$P`` and a maker's code:
``$PUBX``, ``$PMTK``, ``$PSRFEPE``, ``$PSTM``, ``$PTNL``, ...) are recognised by their framing and
checksum and ignored. Anything that is not printable ASCII between ``$`` and the checksum makes
the line invalid (:class:`NmeaError`), never another exception: a u-blox receiver mixes binary
UBX messages into the stream.

The time in a sentence is the time of the *previous* PPS edge (the receiver computes its fix at
the edge and prints it afterwards, tens to hundreds of ms late): see :mod:`.gps`.
"""

from .lines import MAX_LINE, TALKERS, LineReader, RawLine, checksum, parse, sentence
from .sentences import (
    ALT_RANGE_M,
    GEOID_SEP_RANGE_M,
    HDOP_MAX,
    QUALITY_MAX,
    SATS_MAX,
    SPEED_MAX_KN,
    YEARS,
    Gga,
    Gns,
    NmeaError,
    Proprietary,
    Rmc,
    Zda,
)

__all__ = ["NmeaError", "checksum", "sentence", "parse", "Rmc", "Gga", "Gns", "Zda",
           "Proprietary", "LineReader", "RawLine", "TALKERS", "MAX_LINE", "YEARS",
           "ALT_RANGE_M", "GEOID_SEP_RANGE_M", "HDOP_MAX", "SPEED_MAX_KN", "QUALITY_MAX",
           "SATS_MAX"]
