"""Partitioned stages: units run anywhere, results merge to the same bytes, killed runs resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from toy_stage import PartConfig, PartitionedToyStage

from pipelines.executors import make_executor
from pipelines.runner import run_stage
from schemas import Archive

NIGHT = "2012-10-22"
TESTS = Path(__file__).resolve().parent


@pytest.fixture
def many_lines(archive):
    archive.path("tle", night=NIGHT).write_text("".join(f"line {i} " + "x" * i + "\n"
                                                        for i in range(12)))
    PartitionedToyStage.calls = []
    return archive


def test_units_merge_into_one_sorted_table(many_lines):
    run_stage(PartitionedToyStage(), many_lines, NIGHT)
    import pyarrow.parquet as pq

    table = pq.read_table(many_lines.path("toy_lines", night=NIGHT))
    assert table.column("line_no").to_pylist() == list(range(12))
    assert not (many_lines.stage_dir(NIGHT, "toy-parts") / "_parts").exists()


def test_failed_run_resumes_from_the_finished_units(many_lines):
    with pytest.raises(RuntimeError, match="line-005 fails"):
        run_stage(PartitionedToyStage(PartConfig(fail_on="line-005")), many_lines, NIGHT)
    assert PartitionedToyStage.calls[-1] == "line-005"
    PartitionedToyStage.calls = []
    run_stage(PartitionedToyStage(), many_lines, NIGHT)
    # same parameters except fail_on: a different digest, so nothing stale is reused
    assert len(PartitionedToyStage.calls) == 12


def test_resume_reuses_parts_made_from_the_same_inputs(many_lines, monkeypatch):
    stage = PartitionedToyStage()
    original = PartitionedToyStage.merge

    def crash(self, io, results):
        raise KeyboardInterrupt("killed before the merge")

    monkeypatch.setattr(PartitionedToyStage, "merge", crash)
    with pytest.raises(KeyboardInterrupt):
        run_stage(stage, many_lines, NIGHT)
    monkeypatch.setattr(PartitionedToyStage, "merge", original)
    PartitionedToyStage.calls = []
    run_stage(stage, many_lines, NIGHT)
    assert PartitionedToyStage.calls == []


def test_one_and_two_dask_workers_write_identical_bytes(many_lines, tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), *sys.path]))
    run_stage(PartitionedToyStage(), many_lines, NIGHT)
    serial = many_lines.path("toy_lines", night=NIGHT).read_bytes()
    with make_executor(workers=2) as executor:
        assert executor.workers == 2
        run_stage(PartitionedToyStage(), many_lines, NIGHT, force=True, executor=executor)
    assert many_lines.path("toy_lines", night=NIGHT).read_bytes() == serial


_KILLABLE = """
import sys
sys.path.insert(0, {tests!r})
from pipelines.runner import run_stage
from schemas import Archive
from toy_stage import PartConfig, PartitionedToyStage
run_stage(PartitionedToyStage(PartConfig(sleep_s={sleep})), Archive({root!r}), {night!r})
"""


def test_run_killed_with_sigkill_resumes_to_identical_outputs(many_lines, tmp_path):
    root = str(many_lines.root)
    reference = Archive(tmp_path / "reference")
    import shutil

    shutil.copytree(many_lines.night_dir(NIGHT), reference.night_dir(NIGHT))
    run_stage(PartitionedToyStage(PartConfig(sleep_s=0.05)), reference, NIGHT)
    script = _KILLABLE.format(tests=str(TESTS), sleep=0.05, root=root, night=NIGHT)
    proc = subprocess.Popen([sys.executable, "-c", script])
    parts = many_lines.stage_dir(NIGHT, "toy-parts") / "_parts"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(parts.rglob("*.pkl"))) < 4:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 4 <= len(list(parts.rglob("*.pkl"))) < 12
    assert not many_lines.path("toy_lines", night=NIGHT).exists()
    run_stage(PartitionedToyStage(PartConfig(sleep_s=0.05)), many_lines, NIGHT)
    assert not list(many_lines.night_dir(NIGHT).rglob("*.tmp"))  # nothing half-written left
    assert (many_lines.path("toy_lines", night=NIGHT).read_bytes()
            == reference.path("toy_lines", night=NIGHT).read_bytes())


def test_temporary_files_of_a_killed_write_are_swept(many_lines):
    folder = many_lines.path("toy_lines", night=NIGHT).parent
    folder.mkdir(parents=True)
    stale = folder / ".lines.parquet.abc123.tmp"
    stale.write_bytes(b"half")
    run_stage(PartitionedToyStage(), many_lines, NIGHT)
    assert not stale.exists()


def test_units_go_to_a_cluster_in_shrinking_batches_that_end_with_single_units():
    from pipelines.units import batches

    units = [f"u{i:03d}" for i in range(100)]
    tasks = batches(units, workers=2)
    assert [u for b in tasks for u in b] == units
    sizes = [len(b) for b in tasks]
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1
    assert len(tasks) < len(units) / 3
    assert batches(units[:3], workers=1) == [("u000",), ("u001",), ("u002",)]


def test_dearer_units_are_sent_first_and_merged_in_unit_order(many_lines, monkeypatch):
    # line i has i x's: make the longest lines the dearest
    monkeypatch.setattr(PartitionedToyStage, "unit_cost",
                        lambda self, unit: float(int(unit.split("-")[1])), raising=False)
    run_stage(PartitionedToyStage(), many_lines, NIGHT)
    assert PartitionedToyStage.calls == [f"line-{i:03d}" for i in range(11, -1, -1)]
    import pyarrow.parquet as pq

    table = pq.read_table(many_lines.path("toy_lines", night=NIGHT))
    assert table.column("line_no").to_pylist() == list(range(12))


def test_a_unit_saves_its_part_where_it_runs(many_lines, tmp_path):
    from pipelines.units import run_batch

    parts = tmp_path / "parts"
    out = run_batch(PartitionedToyStage(), str(many_lines.root), NIGHT, ("line-003",),
                     str(parts))
    (unit, result, seconds, saved), = out
    assert unit == "line-003" and saved and seconds >= 0
    import pickle

    assert pickle.loads((parts / "line-003.pkl").read_bytes())["lines"].equals(result["lines"])


def test_a_unit_that_cannot_save_its_part_leaves_it_to_the_driver(many_lines, tmp_path):
    from pipelines.units import run_batch

    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    (_, _, _, saved), = run_batch(PartitionedToyStage(), str(many_lines.root), NIGHT,
                                   ("line-001",), str(blocked / "parts"))
    assert not saved
