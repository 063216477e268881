"""The night benchmark's figures as people read them (``skyrange bench``): each beside its
target and its ratio to the last recorded figure (``bench/figures.json``), so that a
regression shows in the table, not only in a later comparison."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from schemas import atomic_write

from .bench import NIGHT_PAIRS, PAPER_S_PER_PAIR, REFERENCE

__all__ = ["format_bench", "read_reference", "record_reference", "comparable"]

#: the figures kept in the reference file (the rest of ``--json`` is detail)
_KEPT = ("scenario", "seed", "pairs", "stages", "end_to_end_s_per_pair", "pairs_per_s",
         "scaling_efficiency", "hardware_efficiency", "night_minutes", "peak_rss_mib")


def read_reference(path: Path = REFERENCE) -> dict | None:
    """The recorded figures, or None (no file, or not readable as the figures)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def record_reference(b: dict, path: Path = REFERENCE) -> Path:
    """Write ``b``'s figures as the new reference (atomically); commit it with the change."""
    data = {k: b.get(k) for k in _KEPT}
    data["stages"] = {name: {"median_s": st["median_s"], "per": st["per"]}
                      for name, st in b["stages"].items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "w") as fh:
        fh.write(json.dumps(data, indent=1, sort_keys=True) + "\n")
    return path


def comparable(b: dict, ref: dict | None) -> bool:
    """Whether ``ref`` was measured on the same night (scenario, seed, pairs) as ``b``."""
    return bool(ref) and all(ref.get(k) == b.get(k) for k in ("scenario", "seed", "pairs"))


def _ratio(now: float | None, then: Any) -> str:
    """``x0.85`` (now over the recorded figure), or blank where there is none."""
    if now is None or not isinstance(then, (int, float)) or not then:
        return ""
    return f"  x{now / then:.2f} of last"


def _mark(ok: bool) -> str:
    return "ok  " if ok else "MISS"


def format_bench(b: dict, ref: dict | None = None) -> str:
    """The figures as a table, each beside its target, the paper's 10 s per pair and (with a
    comparable ``ref``) its ratio to the recorded figure: below 1 is faster for times, above
    1 faster for rates."""
    t = b["targets"]
    ref = ref if comparable(b, ref) else None
    r = ref or {}
    h, w = b.get("frame_shape", (1568, 2352))
    lines = [f"night benchmark: {b['pairs']} pairs of {w} x {h} frames ({b['scenario']} "
             f"scenario, seed {b['seed']})"
             + ("" if ref else "; no recorded figures of this night to compare with"),
             f"  {'stage':12s} {'median':>10s}  {'per':20s} target"]
    for name, st in b["stages"].items():
        target = t["stages"].get(name)
        then = r.get("stages", {}).get(name, {}).get("median_s")
        lines.append(f"  {name:12s} {st['median_s'] * 1e3:8.1f} ms  {st['per']:20s} "
                     + (f"{target * 1e3:4.0f} ms" if target else "   -   ")
                     + _ratio(st["median_s"], then))
    e2e = b["end_to_end_s_per_pair"]
    lines.append(f"  {_mark(e2e <= t['end_to_end_s_per_pair'])} end to end: {e2e:.3f} s per "
                 f"pair per core (target {t['end_to_end_s_per_pair']} s; paper "
                 f"{PAPER_S_PER_PAIR:.0f} s: {PAPER_S_PER_PAIR / e2e:.0f}x faster)"
                 + _ratio(e2e, r.get("end_to_end_s_per_pair")))
    lines += _throughput_lines(b, t, r)
    lines += _scaling_lines(b, t, r)
    peak = b["peak_rss_mib"]
    lines.append(f"  {_mark(peak <= t['peak_rss_mib'])} peak memory: {peak:.0f} MiB in any "
                 f"process (target <= {t['peak_rss_mib']:.0f} MiB per worker)"
                 + _ratio(peak, r.get("peak_rss_mib")))
    return "\n".join(lines)


def _throughput_lines(b: dict, t: dict, r: dict) -> list[str]:
    lines = []
    measured = b["pairs"] >= NIGHT_PAIRS
    for k, v in b["pairs_per_s"].items():
        minutes = b["night_minutes"][k]
        night = (f"this {b['pairs']}-pair night" if measured
                 else f"a {NIGHT_PAIRS}-pair night (from this rate)")
        target = (f" {_mark(minutes <= t['night_minutes'])} (target "
                  f"{t['night_minutes']:.0f} min on 2 cores)" if k == "2" else "")
        lines.append(f"  {k} worker{'s' if k != '1' else ' '}: {v:6.2f} pairs/s "
                     f"({b['seconds'][k]:.1f} s; cluster start {b['cluster_start_s'][k]:.1f} s "
                     f"apart){_ratio(v, r.get('pairs_per_s', {}).get(k))}; {night}: "
                     f"{minutes:.2f} min{target}")
    runs = b.get("all_seconds", {})
    if any(len(v) > 1 for v in runs.values()):
        lines.append("  runs (the median one is shown): " + "; ".join(
            f"{k} worker{'s' if k != '1' else ''} " + ", ".join(f"{s:.1f}" for s in v) + " s"
            for k, v in runs.items()))
    return lines


def _scaling_lines(b: dict, t: dict, r: dict) -> list[str]:
    eff = b["scaling_efficiency"]
    if eff is None:
        return []
    hw = b.get("hardware_efficiency")
    ok = eff >= t["scaling_efficiency"] or (
        hw is not None and eff >= hw - t["hardware_margin"])
    best = b.get("scaling_efficiency_best")
    lines = [f"  {_mark(ok)} scaling efficiency: {eff:.0%} of the median runs"
             + (f", {best:.0%} of the fastest" if best is not None else "")
             + f" (target {t['scaling_efficiency']:.0%}, or within "
               f"{t['hardware_margin']:.0%} of the hardware's)"
             + _ratio(eff, r.get("scaling_efficiency"))]
    if hw is not None:
        runs = ", ".join("/".join(f"{s:.1f}" for s in h) for h in b["hardware_seconds"])
        lines.append(f"       hardware: {b['hardware_pairs_per_s']:.2f} pairs/s from "
                     f"{len(b['hardware_seconds'][0])} 1-worker runs side by side ({runs} s) "
                     f"= {hw:.0%} of {len(b['hardware_seconds'][0])}x one alone; skyrange's "
                     f"cluster reaches {eff / hw:.0%} of that"
                     + _ratio(hw, r.get("hardware_efficiency")))
    return lines
