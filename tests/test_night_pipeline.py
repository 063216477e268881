"""The night pipeline end to end on a simulated night: parallel, deterministic, resumable."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipelines.executors import make_executor
from pipelines.night import run_nights
from schemas import Archive

REPO = Path(__file__).resolve().parents[1]


def _outputs(archive: Archive, night: str) -> dict[str, bytes]:
    """Every stage output of a night (not the provenance records, which carry times)."""
    night_dir = archive.night_dir(night)
    skip = {"raw", "truth"}
    return {p.relative_to(night_dir).as_posix(): p.read_bytes()
            for p in sorted(night_dir.rglob("*"))
            if p.is_file() and p.parts[len(night_dir.parts)] not in skip
            and p.name not in ("_provenance.json", "run.log")
            and p.parent != night_dir}


@pytest.fixture(scope="module")
def serial_run(small_night, tmp_path_factory):
    src, night = small_night
    archive = Archive(tmp_path_factory.mktemp("serial") / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    (report,) = run_nights(archive, [night])
    assert report.error is None
    return archive, night, report


def _copy(small_night, dest) -> tuple[Archive, str]:
    src, night = small_night
    archive = Archive(dest)
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    return archive, night


def test_the_night_runs_every_stage_and_finds_the_satellite(serial_run):
    archive, night, report = serial_run
    assert [r.status for r in report.results] == ["ran"] * len(report.results)
    assert {"pair", "catalog", "calibrate", "difference", "triangulate", "predict",
            "report"} <= {r.stage for r in report.results}
    assert report.summary["tables"]["detections"] >= 8


def test_two_dask_workers_write_the_same_bytes_as_one(serial_run, small_night, tmp_path):
    archive, night, _ = serial_run
    two, _ = _copy(small_night, tmp_path / "two")
    with make_executor(workers=2) as executor:
        (report,) = run_nights(two, [night], executor=executor)
    assert report.error is None
    assert _outputs(two, night) == _outputs(archive, night)


def test_a_second_run_skips_everything(serial_run):
    archive, night, _ = serial_run
    (report,) = run_nights(archive, [night])
    assert {r.status for r in report.results} == {"skipped"}


def test_a_changed_input_reruns_only_the_stages_downstream_of_it(small_night, tmp_path):
    archive, night = _copy(small_night, tmp_path / "a")
    run_nights(archive, [night])
    tle = archive.path("tle", night=night)
    tle.write_text(tle.read_text().replace("GPS TEST", "GPS RENAMED"))
    (report,) = run_nights(archive, [night])
    ran = {r.stage for r in report.results if r.status == "ran"}
    # tracks and orbits read the element sets too (their catalog numbers; the comparison)
    assert ran == {"predict", "triangulate", "tracks", "orbits", "report"}


def test_a_change_that_changes_no_output_stops_where_it_stops(small_night, tmp_path):
    archive, night = _copy(small_night, tmp_path / "a")
    run_nights(archive, [night])
    tle = archive.path("tle", night=night)
    tle.write_text(tle.read_text() + "\n")  # same element sets: same predictions
    (report,) = run_nights(archive, [night])
    # tracks and orbits read the file as well: they rerun, with the same outputs
    assert {r.stage for r in report.results if r.status == "ran"} == {"predict", "tracks",
                                                                       "orbits"}


def test_make_night_redoes_only_what_changed(small_night, tmp_path):
    archive, night = _copy(small_night, tmp_path / "a")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = ["make", "-s", "-C", str(REPO), "night", f"NIGHT={night}",
           f"ARCHIVE={archive.root}", "WORKERS=1"]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    assert "calibrate: ran" in first.stdout
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    assert "calibrate: skipped" in second.stdout and ": ran" not in second.stdout


_RUN = """
import sys
from pipelines.night import run_nights
from schemas import Archive
(report,) = run_nights(Archive(sys.argv[1]), [sys.argv[2]])
sys.exit(1 if report.error else 0)
"""


def test_a_night_killed_with_sigkill_resumes_to_the_same_bytes(serial_run, small_night,
                                                              tmp_path):
    archive, night, _ = serial_run
    killed, _ = _copy(small_night, tmp_path / "killed")
    parts = killed.stage_dir(night, "calibrate") / "_parts"
    proc = subprocess.Popen([sys.executable, "-c", _RUN, str(killed.root), night])
    deadline = time.time() + 120
    while time.time() < deadline and not list(parts.rglob("*.pkl")):
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before the calibrate stage wrote a part"
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    # killed mid-stage: parts written, the stage's table not
    assert list(parts.rglob("*.pkl"))
    assert not killed.path("calibrations", night=night).exists()
    (report,) = run_nights(killed, [night])
    assert report.error is None
    assert _outputs(killed, night) == _outputs(archive, night)
    assert not list(killed.night_dir(night).rglob("*.tmp"))


def test_per_pair_status_counts_the_detections(serial_run):
    from schemas import read_table

    archive, night, report = serial_run
    status = read_table("triangulation_pairs",
                        archive.path("triangulation_pairs", night=night)).to_pandas()
    assert status.n_detections.sum() == report.summary["tables"]["detections"]
    assert (status.n_left[status.status == "ok"] > 0).all()


def test_a_stage_run_alone_on_a_stale_input_is_flagged(small_night, tmp_path, caplog):
    from pipelines.runner import StaleInput, check_producers_current, run_stage
    from stages.base import STAGES

    archive, night = _copy(small_night, tmp_path / "a")
    run_nights(archive, [night])
    tle = archive.path("tle", night=night)
    tle.write_text(tle.read_text().replace("GPS TEST", "GPS RENAMED"))
    run_stage(STAGES["triangulate"](), archive, night, force=True)
    assert "run stage 'predict' first" in caplog.text
    with pytest.raises(StaleInput, match="input predictions is stale"):
        check_producers_current(STAGES["triangulate"], archive, night, strict=True)
    check_producers_current(STAGES["predict"], archive, night, strict=True)  # tle: no producer


_MALLOC = """
import os, sys
from pipelines.executors import tune_worker_malloc
first = tune_worker_malloc()
print(first, tune_worker_malloc())
"""


def test_a_worker_started_with_dask_malloc_trim_gets_large_malloc_thresholds_once():
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    out = subprocess.run([sys.executable, "-c", _MALLOC], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["True", "False"]
    env.pop("MALLOC_TRIM_THRESHOLD_")
    out = subprocess.run([sys.executable, "-c", _MALLOC], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_local_cluster_starts_its_workers_without_malloc_trim():
    from pipelines.executors import make_executor

    with make_executor(workers=2, start_now=True) as ex:
        ex.wait_ready()
        seen = ex.client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
    assert list(seen.values()) == [None, None]
