"""The stage framework end to end with a toy stage: provenance, skip, force, audit."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from toy_stage import ToyConfig, ToyStage

from pipelines.audit import audit_night
from pipelines.runner import MissingInput, run_stage, stage_order
from schemas.errors import ContractError
from stages.base import STAGES, Connection, Stage, StageDeclarationError

NIGHT = "2012-10-22"


@pytest.fixture(autouse=True)
def toy_registered():
    STAGES["toy"] = ToyStage
    ToyStage.calls = 0
    yield
    STAGES.pop("toy", None)


def test_run_writes_outputs_and_provenance(archive):
    result = run_stage(ToyStage(), archive, NIGHT)
    assert result.status == "ran"
    table = pq.read_table(archive.path("toy_lines", night=NIGHT))
    assert table.column("weight").to_pylist() == [10.0, 12.0, 12.0]
    record = json.loads(archive.provenance_path(NIGHT, "toy").read_text())
    assert record["stage"] == "toy" and record["stage_version"] == "1"
    assert record["params"] == {"factor": 2.0, "label": "toy"}
    assert [i["path"] for i in record["inputs"]] == [f"{NIGHT}/tle.txt"]
    assert [o["path"] for o in record["outputs"]] == [f"{NIGHT}/toy/lines.parquet"]
    assert len(record["outputs"][0]["sha256"]) == 64
    assert {"git", "packages", "host", "started_utc", "finished_utc"} <= set(record)


def test_second_run_with_same_inputs_is_skipped(archive):
    run_stage(ToyStage(), archive, NIGHT)
    assert run_stage(ToyStage(), archive, NIGHT).status == "skipped"
    assert ToyStage.calls == 1


def test_force_runs_again(archive):
    run_stage(ToyStage(), archive, NIGHT)
    assert run_stage(ToyStage(), archive, NIGHT, force=True).status == "ran"
    assert ToyStage.calls == 2


def test_changed_input_runs_again(archive):
    run_stage(ToyStage(), archive, NIGHT)
    archive.path("tle", night=NIGHT).write_text("TOY 2\n")
    result = run_stage(ToyStage(), archive, NIGHT)
    assert (result.status, ToyStage.calls) == ("ran", 2)


def test_changed_parameter_runs_again(archive):
    run_stage(ToyStage(), archive, NIGHT)
    assert run_stage(ToyStage(ToyConfig(factor=3.0)), archive, NIGHT).status == "ran"


def test_changed_stage_version_runs_again(archive, monkeypatch):
    run_stage(ToyStage(), archive, NIGHT)
    monkeypatch.setattr(ToyStage, "version", "2")
    assert run_stage(ToyStage(), archive, NIGHT).status == "ran"


def test_tampered_output_runs_again(archive):
    run_stage(ToyStage(), archive, NIGHT)
    archive.path("toy_lines", night=NIGHT).unlink()
    assert run_stage(ToyStage(), archive, NIGHT).status == "ran"


def test_rerun_gives_byte_identical_outputs(archive):
    run_stage(ToyStage(), archive, NIGHT)
    first = archive.path("toy_lines", night=NIGHT).read_bytes()
    run_stage(ToyStage(), archive, NIGHT, force=True)
    assert archive.path("toy_lines", night=NIGHT).read_bytes() == first


def test_crash_mid_run_leaves_no_record_vouching_for_old_outputs(archive, monkeypatch):
    run_stage(ToyStage(), archive, NIGHT)

    def crash(self, io):
        raise RuntimeError("power cut")

    monkeypatch.setattr(ToyStage, "run_night", crash)
    with pytest.raises(RuntimeError):
        run_stage(ToyStage(ToyConfig(factor=5.0)), archive, NIGHT)
    assert not archive.provenance_path(NIGHT, "toy").exists()


def test_missing_input_names_what_to_do(archive):
    archive.path("tle", night=NIGHT).unlink()
    with pytest.raises(MissingInput, match="input 'tle' .* made outside the pipeline"):
        run_stage(ToyStage(), archive, NIGHT)


def test_audit_reports_identical_for_untouched_outputs(archive):
    run_stage(ToyStage(), archive, NIGHT)
    (result,) = audit_night(archive, NIGHT)
    assert result.ok
    assert [o.verdict for o in result.outputs] == ["identical"]


def test_audit_reports_differs_after_one_byte_is_flipped(archive):
    run_stage(ToyStage(), archive, NIGHT)
    path = archive.path("toy_lines", night=NIGHT)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    (result,) = audit_night(archive, NIGHT, "toy")
    assert not result.ok
    assert result.outputs[0].verdict == "differs"
    assert result.outputs[0].detail


def test_audit_uses_the_recorded_parameters(archive):
    run_stage(ToyStage(ToyConfig(factor=7.0)), archive, NIGHT)
    (result,) = audit_night(archive, NIGHT, "toy")
    assert result.ok


def test_audit_of_a_night_without_records_is_an_error(archive):
    with pytest.raises(ContractError, match="no provenance records"):
        audit_night(archive, NIGHT)


def test_stage_order_puts_producers_first():
    @dataclasses.dataclass(frozen=True)
    class NoConfig:
        pass

    class Consumer(Stage):
        name = "consumer"
        version = "1"
        inputs = {"lines": Connection("toy_lines")}
        outputs = {"out": Connection("pairs")}
        Config = NoConfig

        def run_night(self, io):
            pass

    assert [c.name for c in stage_order([Consumer, ToyStage])] == ["toy", "consumer"]


def test_declaring_an_unknown_artifact_fails_early_with_a_hint():
    with pytest.raises(StageDeclarationError, match="unknown artifact type 'nope'; known: "):
        class Bad(Stage):
            name = "bad"
            version = "1"
            outputs = {"x": Connection("nope")}

            def run_night(self, io):
                pass


def test_writing_an_undeclared_output_is_refused(archive, monkeypatch):
    def sneaky(self, io):
        io.write("pairs", None)

    monkeypatch.setattr(ToyStage, "run_night", sneaky)
    with pytest.raises(ContractError, match="'pairs' is not one of its declared outputs"):
        run_stage(ToyStage(), archive, NIGHT)


def test_a_file_the_stage_depends_on_reruns_it_when_it_changes(archive, monkeypatch):
    extra = archive.night_dir(NIGHT) / "extra.txt"
    extra.write_text("v1")
    original = ToyStage.run_night

    def with_extra(self, io):
        io.depend(extra)
        original(self, io)

    monkeypatch.setattr(ToyStage, "run_night", with_extra)
    run_stage(ToyStage(), archive, NIGHT)
    record = json.loads(archive.provenance_path(NIGHT, "toy").read_text())
    assert [e["path"] for e in record["external_inputs"]] == [f"{NIGHT}/extra.txt"]
    assert run_stage(ToyStage(), archive, NIGHT).status == "skipped"
    extra.write_text("v2")
    result = run_stage(ToyStage(), archive, NIGHT)
    assert result.status == "ran" and ToyStage.calls == 2


def test_tuple_parameters_are_current_after_a_round_trip_through_the_record(archive):
    import pandas as pd

    @dataclasses.dataclass(frozen=True)
    class TupleConfig:
        window: tuple = (7, 7)

    class TupleStage(ToyStage):
        name = "toy-tuple"
        Config = TupleConfig

        def run_night(self, io):
            io.write("lines", pd.DataFrame({"line_no": [0], "text": ["x"], "weight": [1.0]}))

    run_stage(TupleStage(), archive, NIGHT)
    assert run_stage(TupleStage(), archive, NIGHT).status == "skipped"


def test_a_frame_header_is_read_again_after_the_frame_is_rewritten(tmp_path, frame_header,
                                                                  small_image):
    from pipelines.runner import ArchiveIO
    from schemas import Archive, write_raw_frame
    from stages.pair import PairStage

    arch = Archive(tmp_path)
    path = arch.path("raw_frame", night=NIGHT, station="feleacu", frame="f0001")
    path.parent.mkdir(parents=True)
    write_raw_frame(path, small_image, frame_header)
    io = ArchiveIO(PairStage(), arch, NIGHT)
    (ref,) = io.refs("frames")
    assert io.read_header(ref).ra_deg == frame_header.ra_deg
    write_raw_frame(path, small_image, dataclasses.replace(frame_header, ra_deg=17.5))
    assert io.read_header(ref).ra_deg == 17.5


def test_a_rerun_in_a_new_process_reads_no_file_to_hash_it(archive, no_hash_memo):
    from pipelines import provenance as prov

    run_stage(ToyStage(), archive, NIGHT)
    assert "tle.txt" in no_hash_memo
    assert (archive.root / ".skyrange" / "hashes" / f"{NIGHT}.json").is_file()
    prov._HASHES.clear()
    prov._STATES.clear()
    no_hash_memo.clear()
    assert run_stage(ToyStage(), archive, NIGHT).status == "skipped"
    assert no_hash_memo == []


def test_an_input_rewritten_to_the_same_size_is_hashed_again(archive, no_hash_memo):
    from pipelines import provenance as prov

    run_stage(ToyStage(), archive, NIGHT)
    prov._HASHES.clear()
    prov._STATES.clear()
    tle = archive.path("tle", night=NIGHT)
    tle.write_text(tle.read_text().replace("TOY 1", "TOY 2"))
    assert run_stage(ToyStage(), archive, NIGHT).status == "ran"


def test_an_unreadable_hash_state_is_only_a_lost_cache(archive, no_hash_memo):
    from pipelines import provenance as prov

    run_stage(ToyStage(), archive, NIGHT)
    (archive.root / ".skyrange" / "hashes" / f"{NIGHT}.json").write_text("{not json")
    prov._HASHES.clear()
    prov._STATES.clear()
    assert run_stage(ToyStage(), archive, NIGHT).status == "skipped"
    assert "tle.txt" in no_hash_memo


def _extra_files(archive):
    """The refs of a stage's inputs, as run_stage gives them: the night's extra*.txt files."""
    return {"x": [type("R", (), {"path": p})()
                  for p in sorted(archive.night_dir(NIGHT).glob("extra*.txt"))]}


def test_inputs_are_hashed_on_the_workers_of_a_cluster(archive, no_hash_memo):
    from pipelines import provenance as prov
    from pipelines.currency import HashPrefetch

    for i in range(12):  # enough files to be worth shipping
        archive.path("tle", night=NIGHT).with_name(f"extra{i}.txt").write_text(str(i))
    on_workers = []

    class TwoWorkers:
        workers = 2

        def map_unordered(self, fn, calls, priority=0):
            for args in calls:
                on_workers.extend(Path(p).name for p in args[0])
                yield fn(*args)

    HashPrefetch().start(ToyStage(), archive, NIGHT, TwoWorkers(), _extra_files(archive)).wait()
    assert sorted(on_workers) == sorted(f"extra{i}.txt" for i in range(12))
    no_hash_memo.clear()
    for p in archive.night_dir(NIGHT).glob("extra*.txt"):
        assert prov.content_hash(p, archive.root) == prov.sha256_file(p)
    assert len(no_hash_memo) == 12  # only the check above read them: the memo answered


def _dag_stages():
    """Three stub stage classes: a and b independent, c reading a's output."""
    def make(name, reads=()):
        return type(name, (), {"name": name, "outputs": {"o": Connection(f"out_{name}", "")},
                               "inputs": {r: Connection(f"out_{r}", "") for r in reads}})
    return [make("a"), make("b"), make("c", reads=("a",))]


def _stub_stages():
    return [type(c.__name__, (c,), {"__init__": lambda self, cfg=None: None})
            for c in _dag_stages()]


_TWO = type("Two", (), {"workers": 2})()


def test_with_a_cluster_a_stage_starts_while_another_waits_for_its_units(monkeypatch):
    import threading

    from pipelines import night as night_mod
    from pipelines.runner import RunResult

    both = threading.Barrier(2, timeout=10)  # a and b must be running at the same time
    order = []

    def fake_run_stage(stage, archive, night, **kw):
        if stage.name == "a":
            kw["dispatched"]()  # a has sent its units to the workers
        if stage.name in ("a", "b"):
            both.wait()
        order.append(stage.name)
        return RunResult(stage.name, night, "ran")

    monkeypatch.setattr(night_mod, "run_stage", fake_run_stage)
    results = night_mod.run_stages(None, NIGHT, _stub_stages(), {}, False, _TWO, None)
    assert [r.stage for r in results] == ["a", "b", "c"]  # in the given order
    assert order.index("c") > order.index("a")


def test_a_stage_working_in_the_driver_is_not_given_company(monkeypatch):
    from pipelines import night as night_mod
    from pipelines.runner import RunResult

    log = []

    def fake_run_stage(stage, archive, night, **kw):
        log.append(("start", stage.name))
        time.sleep(0.05)
        log.append(("end", stage.name))
        return RunResult(stage.name, night, "ran")

    monkeypatch.setattr(night_mod, "run_stage", fake_run_stage)
    night_mod.run_stages(None, NIGHT, _stub_stages(), {}, False, _TWO, None)
    assert log == [("start", "a"), ("end", "a"), ("start", "b"), ("end", "b"),
                   ("start", "c"), ("end", "c")]


def test_without_a_cluster_stages_run_one_after_the_other(monkeypatch):
    from pipelines import night as night_mod
    from pipelines.runner import RunResult

    seen = []
    monkeypatch.setattr(night_mod, "run_stage", lambda stage, archive, night, **kw: (
        seen.append(stage.name) or RunResult(stage.name, night, "ran")))
    night_mod.run_stages(None, NIGHT, _stub_stages(), {}, False, None, None)
    assert seen == ["a", "b", "c"]


def test_a_failing_stage_stops_the_stages_that_depend_on_it(monkeypatch):
    from pipelines import night as night_mod
    from pipelines.runner import RunResult

    seen = []

    def fake_run_stage(stage, archive, night, **kw):
        seen.append(stage.name)
        if stage.name == "a":
            raise ValueError("a breaks")
        return RunResult(stage.name, night, "ran")

    monkeypatch.setattr(night_mod, "run_stage", fake_run_stage)
    with pytest.raises(ValueError, match="a breaks"):
        night_mod.run_stages(None, NIGHT, _stub_stages(), {}, False, _TWO, None)
    assert "c" not in seen


def test_stages_side_by_side_hash_shared_inputs_once(archive, no_hash_memo):
    from pipelines.currency import HashPrefetch

    for i in range(12):
        archive.path("tle", night=NIGHT).with_name(f"extra{i}.txt").write_text(str(i))
    sent = []

    class TwoWorkers:
        workers = 2

        def map_unordered(self, fn, calls, priority=0):
            calls = list(calls)
            for args in calls:
                sent.extend(Path(p).name for p in args[0])
            return (gate.wait(10) and fn(*args) for args in calls)  # still under way

    gate = threading.Event()
    hashes = HashPrefetch()  # one night's run
    first = hashes.start(ToyStage(), archive, NIGHT, TwoWorkers(), _extra_files(archive))
    second = hashes.start(ToyStage(), archive, NIGHT, TwoWorkers(), _extra_files(archive))
    assert second is not None and not second.todo and second.waits  # waits for the first
    gate.set()
    first.wait()
    second.wait()
    assert sorted(sent) == sorted(f"extra{i}.txt" for i in range(12))


def test_a_first_run_hashes_its_inputs_after_reading_them(archive, no_hash_memo, monkeypatch):
    """No record to compare with, so the stage runs at once; the record still has the hashes."""
    from pipelines import provenance as prov

    order = []
    real = ToyStage.run_night
    monkeypatch.setattr(ToyStage, "run_night",
                        lambda self, io: order.append("ran") or real(self, io))
    monkeypatch.setattr(prov, "sha256_file",
                        lambda p, f=prov.sha256_file: order.append("hashed") or f(p))
    run_stage(ToyStage(), archive, NIGHT)
    assert order.index("ran") < order.index("hashed")
    record = json.loads(archive.provenance_path(NIGHT, "toy").read_text())
    tle = archive.path("tle", night=NIGHT)
    assert [i["sha256"] for i in record["inputs"]] == [prov.sha256_file(tle)]


def test_an_input_rewritten_while_the_stage_runs_leaves_no_record(archive, monkeypatch):
    tle = archive.path("tle", night=NIGHT)
    real = ToyStage.run_night

    def rewrite_meanwhile(self, io):
        real(self, io)
        tle.write_text(tle.read_text() + "one more line\n")

    monkeypatch.setattr(ToyStage, "run_night", rewrite_meanwhile)
    with pytest.raises(ContractError, match="changed or vanished while the stage ran"):
        run_stage(ToyStage(), archive, NIGHT)
    assert not archive.provenance_path(NIGHT, "toy").exists()


def test_a_stage_may_start_once_the_outputs_it_reads_are_written(monkeypatch):
    """a's record waits (for hashes); c, which reads a's outputs, starts meanwhile."""
    import threading

    from pipelines import night as night_mod
    from pipelines.runner import RunResult

    c_started = threading.Event()

    def fake_run_stage(stage, archive, night, **kw):
        if stage.name == "a":
            kw["outputs_ready"]()
            assert c_started.wait(10), "c did not start before a's record"
        if stage.name == "c":
            c_started.set()
        return RunResult(stage.name, night, "ran")

    monkeypatch.setattr(night_mod, "run_stage", fake_run_stage)
    results = night_mod.run_stages(None, NIGHT, _stub_stages(), {}, False, _TWO, None)
    assert [r.stage for r in results] == ["a", "b", "c"]


def test_outputs_are_made_durable_before_the_record_vouches_for_them(archive, monkeypatch):
    import os

    synced, real = [], os.fsync

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    run_stage(ToyStage(), archive, NIGHT)
    output = str(archive.path("toy_lines", night=NIGHT).resolve())
    record = archive.provenance_path(NIGHT, "toy").resolve()
    record_at = next(i for i, p in enumerate(synced) if Path(p).name.startswith(
        f".{record.name}."))  # the record's temporary file, fsynced before its rename
    assert output in synced[:record_at]
    assert str(Path(output).parent) in synced[:record_at]  # and the rename into its folder


def test_a_stage_waiting_for_shared_hashes_is_not_held_by_the_stage_that_sent_them(
        archive, no_hash_memo):
    """The sender may fail or be slow; its hashes are released as they arrive."""
    from pipelines.currency import HashPrefetch

    for i in range(12):
        archive.path("tle", night=NIGHT).with_name(f"extra{i}.txt").write_text(str(i))

    class TwoWorkers:
        workers = 2

        def map_unordered(self, fn, calls, priority=0):
            calls = list(calls)
            return (gate.wait(10) and fn(*args) for args in calls)

    gate = threading.Event()
    hashes = HashPrefetch()
    sender = hashes.start(ToyStage(), archive, NIGHT, TwoWorkers(), _extra_files(archive))
    waiter = hashes.start(ToyStage(), archive, NIGHT, TwoWorkers(), _extra_files(archive))
    assert sender.todo and waiter.waits
    gate.set()  # the workers finish
    # the sender never waits for its hashes (it failed): the waiter still goes on
    done = threading.Event()
    threading.Thread(target=lambda: (waiter.wait(), done.set()), daemon=True).start()
    assert done.wait(10)
    assert hashes.in_flight() == []
