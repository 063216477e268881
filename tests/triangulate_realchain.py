"""Issue 8 acceptance on the REAL chain: simulate a night, run the whole night pipeline on it
(pair, catalog, calibrate, difference, rematch, predict, triangulate, report), compare the
detections with the simulator's truth.

Used by the slow test ``tests/test_triangulate_realchain.py`` and, as a script, to print the
sweep table::

    .venv/bin/python tests/triangulate_realchain.py [--cache DIR] [CASE ...]

Simulated nights are cached under ``--cache`` (or ``$SKYRANGE_REALCHAIN_CACHE``) by case name:
a night is simulated again only if its ``case.json`` (scenario, seed, element sets, code
version of the simulator) differs. Everything runs on one process (no dask): the machine is
shared.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from triangulate_standin import evaluate, short_paper_scenario  # noqa: E402

from pipelines.simulate import get_scenario, simulate_night  # noqa: E402
from pipelines.simulate.scenario import MARISEL, Scenario  # noqa: E402
from schemas import Archive  # noqa: E402

SHARED = HERE.parent.parent / "shared" / "testdata"
TLE_REAL = SHARED / "tle_2012-10-22_gnss_molniya.txt"
NIGHT = "2012-10-22"

#: Acceptance figures of issue 8.
ACCEPT = {"meo_rate": 0.95, "heo_rate": 0.85, "false": 0, "meo_mae_km": 25.0,
          "heo_mae_km": 150.0, "within_2sigma": 0.90}


@dataclass(frozen=True)
class Case:
    name: str
    scenario: Scenario
    seed: int
    real_tle: bool = True

    def key(self) -> str:
        blob = json.dumps({"scenario": dataclasses.asdict(self.scenario), "seed": self.seed,
                           "tle": self.real_tle}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cases() -> list[Case]:
    """The paper night (seed 1 and 2, whole) and shortened or changed nights on other seeds."""
    paper = get_scenario("paper")
    short = short_paper_scenario(40.0)
    mirrored = short.with_(name="paper-short-mirrored",
                           stations=(paper.stations[0], dataclasses.replace(MARISEL,
                                                                            mirrored=True)))
    offset = short.with_(name="paper-short-clock",
                         stations=(paper.stations[0], dataclasses.replace(MARISEL,
                                                                          clock_offset_s=0.2)))
    return [
        Case("paper seed 1", paper, 1),
        Case("paper seed 2", paper, 2),
        Case("short seed 3", short, 3),
        Case("short seed 4", short, 4),
        Case("short seed 5", short, 5),
        Case("short seed 6 synthetic TLEs", short, 6, real_tle=False),
        Case("short seed 7 noisy sky", short.with_(name="paper-short-noisy",
                                                     background_dnu=8.0, read_noise_dnu=2.0,
                                                     hot_pixels=400, cosmic_rays_per_frame=8.0),
             7),
        Case("short seed 8 mirrored right camera", mirrored, 8),
        Case("short seed 9 clock offset 0.2 s", offset, 9),
        Case("short seed 10 poor seeing, gradient", short.with_(
            name="paper-short-seeing", seeing_fwhm_px=4.5, gradient_dnu=4.0), 10),
        Case("short seed 11 large pointing errors", short.with_(
            name="paper-short-pointing", offset_px_max=300.0, jitter_px=12.0,
            jump_probability=0.15), 11),
        Case("first 40 pairs seed 12", paper.with_(name="paper-40", max_pairs=40), 12),
        Case("short seed 13 jpeg frames", short.with_(name="paper-short-jpeg",
                                                      jpeg_quality=92), 13),
    ]


#: Cases whose end-to-end figures miss the acceptance for a reason upstream of this stage
#: (measured; the stereo-only figures of these cases still pass).
UPSTREAM: dict[str, str] = {}


def simulated(case: Case, cache: Path) -> Archive:
    """The case's simulated night, from the cache when its key matches."""
    root = cache / case.name.replace(" ", "_").replace(".", "")
    marker = root / "case.json"
    want = {"key": case.key(), "name": case.name}
    if marker.exists() and json.loads(marker.read_text()) == want:
        return Archive(root)
    shutil.rmtree(root, ignore_errors=True)
    archive = Archive(root)
    tle = TLE_REAL if case.real_tle else None
    simulate_night(archive, case.scenario, seed=case.seed, tle_path=tle, night=NIGHT,
                   workers=1)
    marker.write_text(json.dumps(want))
    return archive


def run_case(case: Case, cache: Path, force: bool = False,
             force_stages: tuple[str, ...] = ()) -> dict:
    """Simulate (or reuse), run the whole night pipeline on one process, evaluate.
    ``force_stages`` are run again even if current (code changed, version not yet bumped)."""
    from pipelines.night import run_nights
    from pipelines.runner import run_stage
    from stages.base import STAGES

    t0 = time.time()
    archive = simulated(case, cache)
    t1 = time.time()
    rep = run_nights(archive, [NIGHT], force=force)[0]
    if rep.error:
        raise RuntimeError(f"{case.name}: {rep.error}")
    for name in force_stages:
        run_stage(STAGES[name](), archive, NIGHT, force=True)
    out = evaluate(archive, NIGHT)
    out.update(case=case.name, simulate_s=t1 - t0, pipeline_s=time.time() - t1)
    return out


def run_true_rotations(case: Case, cache: Path) -> dict:
    """The case's night again from differencing on, with the simulator's true rotations in
    place of the calibrate stage's (what calibration costs; the star matches stay)."""
    from triangulate_standin import write_standin_calibrations

    from pipelines.runner import run_stage
    from stages.base import STAGES

    src = simulated(case, cache)
    if not src.path("triangulation_pairs", night=NIGHT).exists():
        run_case(case, cache)
    root = cache / (src.root.name + "__true_rotations")
    shutil.rmtree(root, ignore_errors=True)
    archive = Archive(root)
    shutil.copytree(src.night_dir(NIGHT), archive.night_dir(NIGHT))
    later = ("difference", "rematch", "predict", "triangulate", "report")
    for name in later:
        shutil.rmtree(archive.stage_dir(NIGHT, name), ignore_errors=True)
    write_standin_calibrations(archive, NIGHT)  # over the calibrate stage's table
    for name in later:
        run_stage(STAGES[name](), archive, NIGHT)
    out = evaluate(archive, NIGHT)
    out.update(case=case.name + " (true R)")
    return out


def _pct(v) -> str:
    return "  -  " if v != v else f"{100 * v:5.1f}"


def _km(v) -> str:
    return "   -  " if v != v else f"{v:6.1f}"


def table(results: list[dict]) -> str:
    head = (f"{'case':38s} {'MEO rate':>14s} {'HEO>20 rate':>14s} {'false':>5s} "
            f"{'MAE MEO':>7s} {'MAE HEO':>7s} {'2s MEO':>6s} {'2s HEO':>6s} {'2s all':>6s}"
            f" {'MEO|cand':>8s} {'HEO|cand':>8s}")
    lines = [head, "-" * len(head)]
    for r in results:
        m, h = r["MEO"], r["HEO"]
        both = within_2sigma(r)
        lines.append(
            f"{r['case']:38s} {m['found']:3d}/{m['visible']:3d} {_pct(m['rate'])} "
            f"{h['found']:3d}/{h['visible']:3d} {_pct(h['rate'])} {r['false']:5d} "
            f"{_km(m['mae_km'])}  {_km(h['mae_km'])} {_pct(m['within_2sigma'])}  "
            f"{_pct(h['within_2sigma'])}  {_pct(both)}  "
            f"{m['found_with_candidates']:3d}/{m['with_candidates']:3d}  "
            f"{h['found_with_candidates']:3d}/{h['with_candidates']:3d}")
    lines.append("rates: found / in both fields (Molniya: frames brighter than 20 DNU); MAE in km "
                 "over all detections of the class; 2s: |error| <= 2 sigma; X|cand: found / "
                 "with a differencing candidate on both sides (the stereo stage's own part)")
    return "\n".join(lines)


def within_2sigma(r: dict) -> float:
    """Fraction of the night's identified detections (MEO and Molniya) with |error| <= 2
    sigma."""
    m, h = r["MEO"], r["HEO"]
    n = m["n"] + h["n"]
    if not n:
        return float("nan")
    return ((m["within_2sigma"] * m["n"] if m["n"] else 0)
            + (h["within_2sigma"] * h["n"] if h["n"] else 0)) / n


def failures(r: dict, stereo_only: bool = False) -> list[str]:
    """The acceptance criteria a case misses (empty: it passes). With ``stereo_only`` the
    rates count only the objects that differencing found on both sides (what correspondence
    and triangulation could range)."""
    bad = []
    m, h = r["MEO"], r["HEO"]
    if stereo_only:
        for cls, c, lim in (("MEO", m, ACCEPT["meo_rate"]), ("Molniya >20 DNU", h,
                                                              ACCEPT["heo_rate"])):
            if c["with_candidates"] and c["found_with_candidates"] < lim * c["with_candidates"]:
                bad.append(f"{cls} rate given candidates {c['found_with_candidates']}/"
                           f"{c['with_candidates']}")
    else:
        if m["visible"] and m["rate"] < ACCEPT["meo_rate"]:
            bad.append(f"MEO rate {m['rate']:.3f}")
        if h["visible"] and h["rate"] < ACCEPT["heo_rate"]:
            bad.append(f"Molniya >20 DNU rate {h['rate']:.3f}")
    if r["false"] > ACCEPT["false"]:
        bad.append(f"{r['false']} false detections")
    if m["n"] and m["mae_km"] > ACCEPT["meo_mae_km"]:
        bad.append(f"MEO MAE {m['mae_km']:.1f} km")
    if h["n"] and h["mae_km"] > ACCEPT["heo_mae_km"]:
        bad.append(f"Molniya MAE {h['mae_km']:.1f} km")
    if r.get("unidentified") or r.get("misidentified"):
        bad.append(f"{r['unidentified']} unidentified, {r['misidentified']} misidentified")
    within = within_2sigma(r)
    if within == within and within < ACCEPT["within_2sigma"]:
        bad.append(f"|error| <= 2 sigma for {within:.3f}")
    return bad


def default_cache() -> Path:
    return Path(os.environ.get("SKYRANGE_REALCHAIN_CACHE", "/tmp/skyrange-realchain"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="*", help="case names (default: all)")
    ap.add_argument("--cache", type=Path, default=default_cache())
    ap.add_argument("--force", action="store_true", help="re-run every stage")
    ap.add_argument("--rerun", default="", help="comma-separated stages to re-run anyway")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--true-rotations", action="store_true", help="also run each case from "
                    "differencing on with the simulator's true rotations")
    args = ap.parse_args(argv)
    chosen = [c for c in cases() if not args.cases or c.name in args.cases]
    results = []
    for c in chosen:
        r = run_case(c, args.cache, force=args.force,
                     force_stages=tuple(x for x in args.rerun.split(",") if x))
        results.append(r)
        print(f"{c.name}: simulate {r['simulate_s']:.0f} s, pipeline {r['pipeline_s']:.0f} s,"
              f" {failures(r) or 'pass'}", flush=True)
        if args.true_rotations:
            results.append(run_true_rotations(c, args.cache))
    print(table(results))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float))
    bad = [r["case"] for r in results if failures(r, stereo_only=True)
           or (r["case"] not in UPSTREAM and "(true R)" not in r["case"] and failures(r))]
    if bad:
        print("failing:", ", ".join(bad))
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
