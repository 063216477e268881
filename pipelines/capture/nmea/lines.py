"""NMEA 0183 framing: the checksum, a sentence's framing and address (:func:`parse` hands its
fields to the parser of its type), and the line reader that cuts a byte stream into
sentences."""

from __future__ import annotations

from dataclasses import dataclass, field

from .sentences import PARSERS, Gga, Gns, NmeaError, Proprietary, Rmc, Zda

__all__ = ["checksum", "sentence", "parse", "LineReader", "RawLine", "TALKERS", "MAX_LINE"]

TALKERS = ("GP", "GL", "GN", "GA", "GB", "BD", "GQ", "QZ", "GI", "IN")
MAX_LINE = 96  # the standard says 82 characters; receivers sometimes exceed it a little


def checksum(body: str) -> int:
    """XOR of the characters of ``body`` (what lies between ``$`` and ``*``).

    Raises
    ------
    NmeaError
        ``body`` holds a character that is not printable ASCII (a sentence has none).
    """
    value = 0
    for ch in body:
        code = ord(ch)
        if not 32 <= code < 127:
            raise NmeaError(f"not printable ASCII in the sentence: {ch!r}")
        value ^= code
    return value


def sentence(body: str) -> bytes:
    """``body`` framed as a sentence: ``$body*HH\\r\\n`` (what a receiver sends)."""
    return f"${body}*{checksum(body):02X}\r\n".encode("ascii")


def parse(line: str | bytes, *,
          require_checksum: bool = True) -> Rmc | Gga | Gns | Zda | Proprietary | None:
    """Parse one sentence. Returns None for a valid sentence of another type (GSV, VTG, ...),
    a :class:`Proprietary` for a valid ``$P...`` sentence.

    Raises
    ------
    NmeaError
        Not a sentence, bytes that are not printable ASCII, a wrong or missing checksum, an
        unknown talker, or a malformed field. Never any other exception, whatever the input.
    """
    if not isinstance(line, (str, bytes, bytearray)):
        raise NmeaError(f"a sentence is text or bytes, not {type(line).__name__}")
    if isinstance(line, (bytes, bytearray)):
        try:
            line = bytes(line).decode("ascii")
        except UnicodeDecodeError:
            raise NmeaError("not ASCII") from None
    line = line.strip("\r\n")
    if not line.startswith("$"):
        raise NmeaError(f"does not start with '$': {line[:20]!r}")
    body, star, tail = line[1:].partition("*")
    if not all(32 <= ord(c) < 127 for c in body):
        raise NmeaError("characters that are not printable ASCII in the sentence")
    if star:
        if len(tail) != 2 or not all(c in "0123456789ABCDEFabcdef" for c in tail):
            raise NmeaError(f"checksum must be two hex digits, got {tail!r}")
        try:
            given = int(tail, 16)
        except ValueError:
            raise NmeaError(f"checksum is not hex: {tail!r}") from None
        if given != checksum(body):
            raise NmeaError(f"bad checksum: {tail} given, {checksum(body):02X} computed")
    elif require_checksum:
        raise NmeaError("no checksum")
    address, _, rest = body.partition(",")
    if address.startswith("P") and 4 <= len(address) <= 24 and address.isalnum() \
            and address[:4].isalpha() and address[:4].isupper():
        return Proprietary(address)
    if len(address) != 5 or not address.isalpha() or not address.isupper():
        raise NmeaError(f"address must be 5 capitals (talker + type), got {address!r}")
    talker, kind = address[:2], address[2:]
    if talker not in TALKERS:
        if kind in PARSERS:
            raise NmeaError(f"unknown talker {talker!r}")
        return None
    parser = PARSERS.get(kind)
    return parser(talker, rest.split(",")) if parser else None


@dataclass(frozen=True)
class RawLine:
    text: str
    t_host: float  # when the end of the line arrived


@dataclass
class LineReader:
    """Splits a byte stream into sentences, resynchronising on ``$``.

    Bytes before a ``$`` are garbage; a ``$`` inside a line means the line was cut (a partial
    line, dropped); an over-long line is dropped. Counts of each go to ``stats``.
    """

    max_line: int = MAX_LINE
    _buf: bytearray = field(default_factory=bytearray)
    _in_line: bool = False
    stats: dict[str, int] = field(default_factory=lambda: {
        "lines": 0, "garbage_bytes": 0, "partial": 0, "too_long": 0})

    def feed(self, data: bytes, t_host: float) -> list[RawLine]:
        out = []
        for byte in data:
            if byte == 0x24:  # '$'
                if self._in_line and self._buf:
                    self.stats["partial"] += 1
                self._buf = bytearray(b"$")
                self._in_line = True
            elif not self._in_line:
                if byte not in (0x0A, 0x0D):
                    self.stats["garbage_bytes"] += 1
            elif byte in (0x0A, 0x0D):
                text = self._buf.decode("latin-1")
                self._buf = bytearray()
                self._in_line = False
                self.stats["lines"] += 1
                out.append(RawLine(text, t_host))
            else:
                self._buf.append(byte)
                if len(self._buf) > self.max_line:
                    self.stats["too_long"] += 1
                    self._buf = bytearray()
                    self._in_line = False
        return out
