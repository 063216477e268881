"""What a merge did, file by file: :class:`MergeEntry` rows in a :class:`MergeReport`."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["BAD", "NOT_FOLLOWED", "MergeEntry", "MergeReport"]

#: Statuses that make a merge fail (exit status 1 of ``skyrange merge``).
BAD = ("conflict", "invalid", "missing")
NOT_FOLLOWED = "not followed"  # how the detail of a skipped link begins


@dataclass
class MergeEntry:
    path: str  # relative to the night folder
    status: str  # copied, identical, extended, conflict, invalid, missing, skipped, combined
    station: str | None = None
    sha256: str | None = None
    detail: str | None = None


@dataclass
class MergeReport:
    night: str
    source: str
    dest: str
    entries: list[MergeEntry] = field(default_factory=list)
    stations: tuple[str, ...] = ()
    dry_run: bool = False

    def add(self, path: str, status: str, **kw) -> MergeEntry:
        e = MergeEntry(path, status, **kw)
        self.entries.append(e)
        return e

    def count(self, status: str) -> int:
        return sum(e.status == status for e in self.entries)

    @property
    def ok(self) -> bool:
        return not any(e.status in BAD for e in self.entries)

    def frames(self, status: str = "copied") -> int:
        return sum(e.status == status and e.path.endswith(".fits") and "/original/" not in e.path
                   and e.path.startswith("raw/") for e in self.entries)

    @property
    def links(self) -> list[MergeEntry]:
        """The symbolic links (and other non-regular files) of the source, not followed."""
        return [e for e in self.entries if e.status == "skipped" and e.detail
                and e.detail.startswith(NOT_FOLLOWED)]

    def lines(self) -> list[str]:
        counts = {s: self.count(s) for s in ("copied", "identical", "extended", "combined",
                                             "skipped", "conflict", "invalid", "missing")}
        verb = "would merge" if self.dry_run else ("merged" if self.ok else "partly merged")
        head = (f"{verb} night {self.night} from {self.source} into {self.dest}: "
                f"{self.frames()} new frames; "
                + ", ".join(f"{v} {k}" for k, v in counts.items() if v))
        out = [head, f"stations of the night: {', '.join(self.stations) or '-'}"]
        links = self.links
        for e in self.entries:
            if e.status in BAD or e.status in ("extended", "combined") or e in links:
                out.append(f"  {e.status.upper() if e.status in BAD else e.status}: {e.path}"
                           + (f": {e.detail}" if e.detail else ""))
        if not self.ok:
            done = self.count("copied") + self.count("extended") + self.count("combined")
            bad = sum(self.count(s) for s in BAD)
            would = "would be" if self.dry_run else "were"
            out.append(f"PARTIAL merge: {done} files {would} copied, {bad} not (listed above); "
                       "nothing was overwritten. Resolve those files (they differ or do not "
                       "verify) and merge again: the rerun copies the rest and completes it")
        return out

