"""The ``skyrange`` command line.

Core commands live here (stages, nights, run, audit); every module in ``pipelines.commands``
adds its own through ``register(subparsers)``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import pkgutil
import sys
import time
from typing import Any

import stages as _stages  # noqa: F401  (registers the product's stages)
from schemas import ENV_VAR, Archive
from schemas.errors import ContractError
from stages.base import STAGES, Stage

from . import commands
from .audit import audit_night
from .runner import NOT_RUN, stage_order

__all__ = ["main", "build_parser", "archive_from", "EXIT_INCOMPLETE"]

#: ``skyrange run``'s exit status when every stage that could run did, but some could not: a
#: night lacks what no stage makes (a second station, a star catalog, element sets), and the
#: "not run" line says what to give. 1 is a failure (a stage raised), 2 an error of usage.
EXIT_INCOMPLETE = 3


def archive_from(args: argparse.Namespace) -> Archive:
    """The archive chosen by ``--archive``, else ``$SKYRANGE_ARCHIVE``, else ``./archive``."""
    return Archive(getattr(args, "archive", None))


def _parse_set(stage_cls, items: list[str]) -> Any:
    values: dict[str, Any] = {}
    types = {p["name"]: p["type"] for p in stage_cls.params()}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in types:
            raise ContractError(f"--set {item!r}: expected KEY=VALUE with KEY one of "
                                f"{sorted(types) or 'nothing (the stage has no parameters)'}")
        typ = types[key]
        if typ == "bool":
            if raw.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ContractError(f"--set {key}: {raw!r} is not a boolean")
            values[key] = raw.lower() in ("true", "1", "yes")
        elif typ in ("int", "float"):
            try:
                values[key] = int(raw) if typ == "int" else float(raw)
            except ValueError:
                raise ContractError(f"--set {key}: {raw!r} is not a {typ}") from None
        else:
            values[key] = raw
    return stage_cls.config_from(values) if values else None


def cmd_stages(args: argparse.Namespace) -> int:
    rows = []
    for cls in stage_order():
        rows.append({"name": cls.name, "version": cls.version,
                     "doc": (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "",
                     "inputs": {k: c.artifact for k, c in cls.inputs.items()},
                     "outputs": {k: c.artifact for k, c in cls.outputs.items()},
                     "needs_stereo": cls.needs_stereo, "on_demand": cls.on_demand,
                     "params": cls.params()})
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    if not rows:
        print("no stages registered")
    for r in rows:
        print(f"{r['name']} (version {r['version']}): {r['doc']}")
        print("  inputs:  " + (", ".join(f"{k}={v}" for k, v in r["inputs"].items()) or "-"))
        print("  outputs: " + ", ".join(f"{k}={v}" for k, v in r["outputs"].items()))
        if r["needs_stereo"]:
            print("  stereo: needs two stations (not run on a night of one)")
        if r["on_demand"]:
            print(f"  on demand: `skyrange run NIGHT --stage {r['name']}` runs it; a night's "
                  "run keeps it current once it has run there")
        for p in r["params"]:
            print(f"  --set {p['name']}={p['default']!r}  ({p['type']}) {p['doc']}")
    return 0


def cmd_nights(args: argparse.Namespace) -> int:
    archive = archive_from(args)
    nights = archive.nights()
    if args.json:
        print(json.dumps(nights))
    elif not nights:
        print(f"no nights in {archive.root} (set --archive or ${ENV_VAR})")
    else:
        print("\n".join(nights))
    return 0


def _print_report(report, archive: Archive) -> None:
    if report.error and not report.logged:  # refused: nothing ran, nothing in its run.log
        print(f"{report.night}: FAILED: {report.error}")
    elif report.error:
        print(f"{report.night}: FAILED after {report.seconds:.1f} s: {report.error} "
              f"(traceback in {archive.night_dir(report.night) / 'run.log'})")
    producers = {c.artifact: name for name, cls in STAGES.items() for c in cls.outputs.values()}
    for r in report.results:
        if r.status == NOT_RUN:
            continue
        extra = f" ({r.reason})" if r.reason else ""
        if r.without:
            stages = sorted({producers.get(a, "?") for a in r.without})
            extra += (f" without {', '.join(r.without)} (stage{'s' * (len(stages) > 1)} "
                      f"{', '.join(stages)} not run)")
        print(f"{report.night} {r.stage}: {r.status}{extra}, {len(r.outputs)} outputs, "
              f"{r.seconds:.2f} s")
        for w in r.warnings:
            print(f"{report.night} {r.stage}: warning: {w}")
    summary = report.summary
    if summary.get("status"):
        for name, counts in summary["status"].items():
            print(f"{report.night}   {name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if summary.get("tables", {}).get("detections") is not None:
        print(f"{report.night}   detections: {summary['tables']['detections']}")
    for name, reasons in summary.get("failures", {}).items():
        for reason, n in reasons.items():
            print(f"{report.night}   {name} {n} x {reason}")
    # last: one line per thing the night lacks, with every stage it kept from running
    causes: dict[str, list[str]] = {}
    for r in report.results:
        if r.status == NOT_RUN:
            causes.setdefault(r.reason, []).append(r.stage)
    for reason, names in causes.items():
        reason = reason.removeprefix(f"night {report.night}: ")
        print(f"{report.night}: not run: {', '.join(names)}: {reason}")


def cmd_run(args: argparse.Namespace) -> int:
    from .executors import make_executor
    from .night import Progress, run_nights

    archive = archive_from(args)
    configs = {}
    if args.stage:
        if args.stage not in STAGES:
            raise ContractError(f"unknown stage {args.stage!r}; known: {', '.join(sorted(STAGES))}")
        chosen = [STAGES[args.stage]]
        configs[args.stage] = _parse_set(chosen[0], args.set or [])
    else:
        if args.set:
            raise ContractError("--set needs --stage (parameters belong to one stage)")
        chosen = None  # each night's: run_nights chooses (on-demand stages once they ran)
    if not STAGES:
        print("no stages registered: nothing to run")
        return 0
    t0 = time.time()
    split = any(cls.run_unit is not Stage.run_unit for cls in chosen or stage_order())
    with make_executor(args.workers, args.scheduler, start_now=split) as executor:
        reports = run_nights(archive, args.nights, stages=chosen, configs=configs,
                             force=args.force, executor=executor, progress=Progress(),
                             verify=args.verify)
    for report in reports:
        _print_report(report, archive)
    failed = [r.night for r in reports if r.error]
    incomplete = [r.night for r in reports
                  if not r.error and any(x.status == NOT_RUN for x in r.results)]
    print(f"{len(reports)} night(s) in {time.time() - t0:.1f} s"
          + (f"; failed: {', '.join(failed)}" if failed else "")
          + (f"; incomplete (stages not run, exit status {EXIT_INCOMPLETE}): "
             f"{', '.join(incomplete)}" if incomplete else ""))
    return 1 if failed else EXIT_INCOMPLETE if incomplete else 0


def cmd_audit(args: argparse.Namespace) -> int:
    archive = archive_from(args)
    audits = audit_night(archive, args.night, args.stage)
    if args.json:
        print(json.dumps([{"stage": a.stage, "night": a.night, "ok": a.ok, "notes": a.notes,
                           "inputs": [vars(i) for i in a.inputs],
                           "outputs": [vars(o) for o in a.outputs]} for a in audits], indent=2))
    else:
        for a in audits:
            print(f"{a.night} {a.stage}: {'identical' if a.ok else 'DIFFERS'}")
            for note in a.notes:
                print(f"  note: {note}")
            for o in a.inputs:
                print(f"  {o.verdict:9s} {o.path}: {o.detail}")
            for o in a.outputs:
                print(f"  {o.verdict:9s} {o.path}" + (f": {o.detail}" if o.detail else ""))
    return 0 if all(a.ok for a in audits) else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skyrange",
        description="Detect and range Earth-orbiting objects from synchronised stereo image "
                    "pairs (Danescu et al., Sensors 2014).")
    parser.add_argument("--archive", metavar="DIR",
                        help=f"archive root (default: ${ENV_VAR}, else ./archive)")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("stages", help="list the stages with inputs, outputs and parameters")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_stages)

    p = sub.add_parser("nights", help="list the nights in the archive")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_nights)

    p = sub.add_parser(
        "run", help="run the stages (or one) on nights; skips what is current",
        description="Runs the stages in dependency order on each night, skipping those whose "
                    "outputs are current (by content hash); an on-demand stage (`skyrange "
                    "stages` says which) only with --stage, or once it has run on the night. "
                    "Each night is locked while it runs: "
                    "a night another run, audit or merge is writing is refused, naming it. A "
                    "night that lacks something no stage makes (a "
                    "second station, a star catalog, element sets) runs the stages that do "
                    "not need it; one line says which stages were not run and what to give.",
        epilog=f"exit status: 0 every stage ran or was current; {EXIT_INCOMPLETE} some stages "
               "were not run for lack of an input (the 'not run' lines say what to give), "
               "the others ran; 1 a stage failed on some night; 2 a usage or archive error")
    p.add_argument("nights", nargs="+", metavar="NIGHT")
    p.add_argument("--stage", help="run only this stage")
    p.add_argument("--force", action="store_true", help="run even if the outputs are current")
    p.add_argument("--verify", action="store_true",
                   help="read every input and output again to hash it, whatever the hash memo "
                        "says (by default a file is read again only when its inode, size, "
                        "mtime or ctime changed)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a parameter of --stage (repeatable)")
    p.add_argument("--workers", type=int, default=None,
                   help="dask LocalCluster workers (default: one per core; 1 = no dask)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on an existing dask.distributed scheduler instead")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("audit", help="re-run stages from their provenance records and compare "
                                     "(exit status 1 if anything differs)",
                       description="Reads every input and output each record names again and "
                                   "hashes it; re-runs the stage into a temporary folder and "
                                   "compares. An input or output that is not what its record "
                                   "says, or an output the re-run makes otherwise, is a "
                                   "difference (exit status 1). Holds the night's writer lock: "
                                   "refused while a run or merge writes the night.")
    p.add_argument("night", metavar="NIGHT")
    p.add_argument("--stage", help="audit only this stage")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_audit)

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    for handler in logging.getLogger().handlers:
        handler.setLevel(level)  # the per-night log files take INFO whatever the console shows
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ContractError, KeyError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"skyrange: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
