"""The night manifests of a merge: the destination's, with what the source's adds."""

from __future__ import annotations

import dataclasses

from schemas import Archive, ContractError, NightManifest, write_manifest

from .report import MergeReport

__all__ = ["combine_manifests", "merge_manifest"]


def _union_by_id(kind: str, mine: tuple, theirs: tuple, problems: list[str]) -> list:
    """``mine`` plus the entries of ``theirs`` with new ids; an id with other values keeps
    ``mine`` and is reported in ``problems``."""
    out = list(mine)
    for item in theirs:
        have = next((x for x in out if x.id == item.id), None)
        if have is None:
            out.append(item)
        elif have != item:
            problems.append(f"{kind} {item.id} differs between the manifests (kept this "
                            f"archive's): {have} / {item}")
    return out


def combine_manifests(dest: NightManifest, src: NightManifest) -> tuple[NightManifest, list[str]]:
    """``dest`` with the stations, regions and schedule entries of ``src`` it lacks; the
    problems (the same id with other values), where ``dest``'s values are kept."""
    problems = []
    if dest.night != src.night:
        raise ContractError(f"cannot merge night {src.night!r} into night {dest.night!r}")
    stations = _union_by_id("station", dest.stations, src.stations, problems)
    sides = [s.side for s in stations if s.side]
    if len(sides) != len(set(sides)):
        problems.append(f"two stations claim the same side: "
                        f"{', '.join(f'{s.id}={s.side}' for s in stations)}")
    regions = _union_by_id("region", dest.regions, src.regions, problems)
    schedule = list(dest.schedule) + [e for e in src.schedule if e not in dest.schedule]
    files = {}
    for key in ("tle_file", "catalog_file"):
        a, b = getattr(dest, key), getattr(src, key)
        if a and b and a != b:
            problems.append(f"{key} is {a!r} here and {b!r} in the source (kept {a!r})")
        files[key] = a or b
    out = dataclasses.replace(dest, stations=tuple(stations), regions=tuple(regions),
                              schedule=tuple(sorted(schedule, key=lambda e: e.start_utc)),
                              **files)
    return out, problems



def merge_manifest(src_manifest: NightManifest, dest: Archive, night: str,
                    report: MergeReport, dry_run: bool) -> None:
    path = dest.path("night_manifest", night=night)
    if not path.exists():
        if not dry_run:
            write_manifest(path, src_manifest)
        report.add("night.toml", "copied",
                   detail=f"stations {', '.join(s.id for s in src_manifest.stations)}")
        report.stations = tuple(s.id for s in src_manifest.stations)
        return
    current = dest.manifest(night)
    combined, problems = combine_manifests(current, src_manifest)
    for problem in problems:
        report.add("night.toml", "conflict", detail=problem)
    report.stations = tuple(s.id for s in combined.stations)
    if combined == current:
        report.add("night.toml", "identical", detail="nothing new in the source's manifest")
        return
    added = [s.id for s in combined.stations if s not in current.stations]
    if not dry_run:
        write_manifest(path, combined)
    report.add("night.toml", "combined",
               detail=f"stations now {', '.join(report.stations)}"
                      + (f" ({', '.join(added)} added)" if added else ""))

