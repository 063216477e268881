"""The night pipeline: every stage in order, on one or many nights, with a summary.

Nights run concurrently (one driver thread each) and share one executor, so the units of all
nights' stages keep every worker busy. A failing night is recorded and the others go on.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from schemas import Archive, ContractError, get_artifact, read_table
from stages.base import Stage

from .runner import RunResult, run_stage, stage_order

__all__ = ["NightReport", "run_nights", "night_summary", "Progress"]

log = logging.getLogger("skyrange.night")
_current = threading.local()


@dataclass
class NightReport:
    night: str
    results: list[RunResult] = field(default_factory=list)
    error: str | None = None
    seconds: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)


class Progress:
    """A one-line progress bar per night and stage on a terminal, log lines otherwise."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._lock = threading.Lock()
        self._last: dict[tuple[str, str], int] = {}

    def __call__(self, night: str, stage: str, done: int, total: int) -> None:
        with self._lock:
            if self.tty:
                width = 30
                filled = int(width * done / max(total, 1))
                bar = "#" * filled + "-" * (width - filled)
                end = "\n" if done == total else ""
                self.stream.write(f"\r{night} {stage:12s} [{bar}] {done}/{total}{end}")
                self.stream.flush()
            else:
                step = max(total // 10, 1)
                key = (night, stage)
                if done == total or done - self._last.get(key, -step) >= step:
                    self._last[key] = done
                    log.info("%s %s: %d/%d units", night, stage, done, total)


class _NightFilter(logging.Filter):
    def __init__(self, night: str):
        super().__init__()
        self.night = night

    def filter(self, record: logging.LogRecord) -> bool:
        return getattr(_current, "night", None) == self.night


def night_summary(archive: Archive, night: str) -> dict[str, Any]:
    """What a night's outputs say: rows per table, statuses and failure reasons."""
    out: dict[str, Any] = {"tables": {}, "status": {}, "failures": {}}
    for stage_dir in sorted(p for p in archive.night_dir(night).iterdir() if p.is_dir()):
        record = stage_dir / "_provenance.json"
        if not record.exists():
            continue
        import json

        for o in json.loads(record.read_text()).get("outputs", []):
            art = get_artifact(o["artifact"])
            if art.storage != "parquet":
                continue
            table = read_table(art, archive.root / o["path"])
            out["tables"][art.name] = out["tables"].get(art.name, 0) + table.num_rows
            if "status" in table.column_names:
                counts = Counter(table.column("status").to_pylist())
                out["status"][art.name] = dict(sorted(counts.items()))
                if "reason" in table.column_names:
                    bad = Counter(
                        f"{s}: {r}" for s, r in zip(table.column("status").to_pylist(),
                                                    table.column("reason").to_pylist(),
                                                    strict=True)
                        if s not in ("ok", "paired") and r)
                    if bad:
                        out["failures"][art.name] = dict(bad.most_common(10))
    return out


def _run_one(archive: Archive, night: str, stages: list[type[Stage]], configs: dict,
             force: bool, executor, progress) -> NightReport:
    _current.night = night
    report = NightReport(night)
    t0 = time.time()
    log_path = archive.night_dir(night) / "run.log"
    handler = logging.FileHandler(log_path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    handler.addFilter(_NightFilter(night))
    handler.setLevel(logging.INFO)
    root = logging.getLogger("skyrange")
    root.addHandler(handler)
    if root.level == logging.NOTSET or root.level > logging.INFO:
        root.setLevel(logging.INFO)
    try:
        log.info("night %s: running %s", night, ", ".join(s.name for s in stages))
        for cls in stages:
            stage = cls(configs.get(cls.name))
            result = run_stage(stage, archive, night, force=force, executor=executor,
                               progress=progress)
            report.results.append(result)
        report.summary = night_summary(archive, night)
    except (ContractError, OSError, ValueError, KeyError, RuntimeError) as exc:
        report.error = f"{type(exc).__name__}: {exc}"
        log.exception("night %s failed", night)
    finally:
        report.seconds = time.time() - t0
        root.removeHandler(handler)
        handler.close()
    return report


def run_nights(archive: Archive, nights: list[str], *, stages: list[type[Stage]] | None = None,
               configs: dict[str, Any] | None = None, force: bool = False, executor=None,
               progress=None, parallel_nights: int = 4) -> list[NightReport]:
    """Run ``stages`` (default: all, in dependency order) on each night; reports in order."""
    chosen = stages if stages is not None else stage_order()
    for night in nights:
        archive.night_dir(night)
        if not archive.path("night_manifest", night=night).exists():
            raise ContractError(f"night {night}: no night.toml in {archive.night_dir(night)} "
                                f"(nights here: {', '.join(archive.nights()) or 'none'})")
    configs = configs or {}
    with ThreadPoolExecutor(max_workers=max(1, min(parallel_nights, len(nights)))) as pool:
        futures = [pool.submit(_run_one, archive, n, chosen, configs, force, executor,
                               progress) for n in nights]
        return [f.result() for f in futures]
