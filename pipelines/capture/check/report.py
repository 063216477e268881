"""What ``skyrange check`` found: each :class:`Finding` a topic, a level and a message in plain
words, gathered in a :class:`CheckReport`."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["OK", "WARN", "PROBLEM", "Finding", "CheckReport"]

OK, WARN, PROBLEM = "ok", "warning", "problem"


@dataclass
class Finding:
    topic: str  # config, gps, time, trigger, mount, disk, catalog
    level: str  # ok, warning, problem
    message: str


@dataclass
class CheckReport:
    findings: list[Finding] = field(default_factory=list)

    def add(self, topic: str, level: str, message: str) -> None:
        self.findings.append(Finding(topic, level, message))

    @property
    def problems(self) -> list[Finding]:
        return [f for f in self.findings if f.level == PROBLEM]

    @property
    def ok(self) -> bool:
        return not self.problems

    def topics(self, level: str = PROBLEM) -> set[str]:
        return {f.topic for f in self.findings if f.level == level}

    def lines(self) -> list[str]:
        mark = {OK: "ok     ", WARN: "WARNING", PROBLEM: "PROBLEM"}
        out = [f"{mark[f.level]} {f.topic:8s} {f.message}" for f in self.findings]
        n, w = len(self.problems), sum(f.level == WARN for f in self.findings)
        out.append("ready for the night" + (f" ({w} warnings)" if w else "") if not n else
                   f"NOT READY: {n} problem{'s' if n > 1 else ''} to fix before the night"
                   + (f", {w} warnings" if w else ""))
        return out

