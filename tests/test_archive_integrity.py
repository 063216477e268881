"""What the archive promises against hostile or careless changes (issue 16, items 1-3).

Records are data and are refused when they name a file outside their stage's folder; integrity
is decided by content hashes, never by file times (the hash memo is keyed on inode, size,
mtime and ctime, and is only an optimisation); one writer per night holds a lock.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pipelines import provenance as prov
from pipelines.audit import audit_night
from pipelines.cli import main
from pipelines.locks import NightLocked, night_lock
from pipelines.night import run_nights
from schemas import Archive, ContractError
from stages.pair import PairStage

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ran_night(small_night, tmp_path_factory):
    """The small night with every stage run once (~10 s), shared: copy it to change it."""
    src, night = small_night
    archive = Archive(tmp_path_factory.mktemp("integrity") / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    (report,) = run_nights(archive, [night])
    assert report.error is None
    return archive, night


@pytest.fixture
def ran_copy(ran_night, tmp_path):
    """A private copy of the ran night (its records and outputs), to change: (archive, night).
    Its hash memo is not copied: the first run in the copy makes it."""
    src, night = ran_night
    archive = Archive(tmp_path / "archive")
    shutil.copytree(src.night_dir(night), archive.night_dir(night))
    return archive, night


def _run_pair(archive: Archive, night: str) -> str:
    (report,) = run_nights(archive, [night], stages=[PairStage])
    assert report.error is None, report.error
    return report.results[0].status


def _record(archive: Archive, night: str, stage: str) -> dict:
    return json.loads(archive.provenance_path(night, stage).read_text())


def _write_record(archive: Archive, night: str, stage: str, record: dict) -> None:
    archive.provenance_path(night, stage).write_text(json.dumps(record))


# --- 1. a record names files only inside its stage's folder ------------------------------------

def _forge(archive: Archive, night: str, victim: Path, how: str) -> None:
    stage_dir = archive.stage_dir(night, "pair")
    if how == "absolute":
        rel = str(victim)
    elif how == "dotdot":
        rel = os.path.relpath(victim, archive.root)  # ../victim.txt
    elif how == "dotdot-inside":
        rel = f"{night}/pair/../../" + os.path.relpath(victim, archive.root)
    else:  # a symbolic link in the stage's folder to the file outside
        (stage_dir / "link.parquet").symlink_to(victim)
        rel = f"{night}/pair/link.parquet"
    record = _record(archive, night, "pair")
    record["outputs"].append({"artifact": "pairs", "data_id": {"night": night}, "path": rel,
                              "sha256": "0" * 64, "size": 1})
    _write_record(archive, night, "pair", record)


@pytest.mark.parametrize("how", ["absolute", "dotdot", "dotdot-inside", "symlink"])
def test_a_record_naming_a_file_outside_its_stage_folder_is_refused_and_deletes_nothing(
        ran_copy, tmp_path, capsys, how):
    archive, night = ran_copy
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    _forge(archive, night, victim, how)
    capsys.readouterr()
    status = main(["--archive", str(archive.root), "run", night, "--workers", "1", "--force"])
    out, err = capsys.readouterr()
    assert status != 0
    assert victim.read_text() == "keep me"
    lines = (out + err).strip().splitlines()
    assert len(lines) == 1
    assert str(archive.provenance_path(night, "pair")) in lines[0]
    assert "refused" in lines[0]
    # nothing of the night was touched either: every record is still there
    assert archive.provenance_path(night, "report").is_file()


def test_audit_refuses_a_record_naming_a_file_outside_its_stage_folder(ran_copy, tmp_path,
                                                                        capsys):
    archive, night = ran_copy
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    _forge(archive, night, victim, "absolute")
    assert main(["--archive", str(archive.root), "audit", night, "--stage", "pair"]) == 2
    assert str(archive.provenance_path(night, "pair")) in capsys.readouterr().err
    assert victim.read_text() == "keep me"


def test_a_record_naming_an_input_outside_its_night_is_refused(ran_copy, tmp_path):
    archive, night = ran_copy
    record = _record(archive, night, "pair")
    record["inputs"][0]["path"] = "../elsewhere/frame.fits"
    _write_record(archive, night, "pair", record)
    with pytest.raises(prov.UnsafeRecord, match="input path '../elsewhere/frame.fits'"):
        run_nights(archive, [night], stages=[PairStage])


# --- 2. integrity by content, not by file times -------------------------------------------------

def _frame(archive: Archive, night: str) -> Path:
    return sorted(archive.night_dir(night).glob("raw/*/*.fits"))[0]


def _data_offset(path: Path) -> int:
    """Where the first HDU's pixels start (after its header's END card)."""
    raw = path.read_bytes()
    for card in range(0, len(raw), 80):
        if raw[card:card + 8] == b"END     ":
            return -(-(card + 80) // 2880) * 2880
    raise AssertionError(f"{path}: no END card")


def _tamper(path: Path, offset: int, how: str, mtime: str) -> None:
    """Change one byte of ``path``: in place (same inode) or by replacing the file; with its
    mtime kept (restored with os.utime) or changed."""
    st = path.stat()
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    if how == "in-place":
        with open(path, "r+b") as fh:
            fh.seek(offset)
            fh.write(bytes([data[offset]]))
    else:
        tmp = path.with_name(path.name + ".new")
        tmp.write_bytes(bytes(data))
        tmp.replace(path)
    if mtime == "kept":
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    else:
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))
    assert path.stat().st_size == st.st_size


def _target(archive: Archive, night: str, what: str) -> tuple[Path, int]:
    if what == "input":  # one pixel of a raw frame
        frame = _frame(archive, night)
        return frame, _data_offset(frame) + 1000
    table = archive.night_dir(night) / "pair" / "pairs.parquet"
    return table, table.stat().st_size // 2


MATRIX = [(what, how, mtime) for what in ("input", "output")
          for how in ("in-place", "replaced") for mtime in ("kept", "changed")]


@pytest.mark.parametrize(("what", "how", "mtime"), MATRIX)
def test_audit_finds_every_tampering_and_names_the_file(ran_copy, capsys, what, how, mtime):
    archive, night = ran_copy
    assert _run_pair(archive, night) == "skipped"  # the memo knows every file of the stage
    path, offset = _target(archive, night, what)
    _tamper(path, offset, how, mtime)
    capsys.readouterr()
    assert main(["--archive", str(archive.root), "audit", night, "--stage", "pair"]) == 1
    out = capsys.readouterr().out
    rel = path.relative_to(archive.root).as_posix()
    (line,) = [x for x in out.splitlines() if rel in x]
    assert line.split()[0] == "differs" and "since the record" in line


@pytest.mark.parametrize(("what", "how", "mtime"), MATRIX)
def test_run_recomputes_after_every_tampering(ran_copy, what, how, mtime):
    archive, night = ran_copy
    assert _run_pair(archive, night) == "skipped"
    path, offset = _target(archive, night, what)
    _tamper(path, offset, how, mtime)
    assert _run_pair(archive, night) == "ran"
    recorded = {o["path"]: o["sha256"] for o in _record(archive, night, "pair")["outputs"]}
    table = archive.night_dir(night) / "pair" / "pairs.parquet"
    # an output tampered with is made again; either way the record vouches for what is there
    assert recorded[table.relative_to(archive.root).as_posix()] == prov.sha256_file(table)
    assert all(a.ok for a in audit_night(archive, night, "pair"))


@pytest.mark.parametrize("memo", ["kept", "stale", "deleted", "garbage"])
def test_a_stale_or_deleted_hash_memo_gives_the_same_decisions(ran_copy, no_hash_memo, memo):
    archive, night = ran_copy
    assert _run_pair(archive, night) == "skipped"
    memo_file = archive.root / ".skyrange" / "hashes" / f"{night}.json"
    before = memo_file.read_text()
    frame = _frame(archive, night)
    _tamper(frame, _data_offset(frame) + 1000, "in-place", "kept")
    if memo == "stale":  # the memo of before the change, as a backup restored would have it
        memo_file.write_text(before)
    elif memo == "deleted":
        memo_file.unlink()
    elif memo == "garbage":
        memo_file.write_text("{not json")
    prov._HASHES.clear()
    prov._STATES.clear()
    assert _run_pair(archive, night) == "ran"
    prov._HASHES.clear()
    prov._STATES.clear()
    assert _run_pair(archive, night) == "skipped"


def test_run_verify_reads_every_input_and_output_again(ran_copy, no_hash_memo, capsys):
    archive, night = ran_copy
    assert _run_pair(archive, night) == "skipped"
    # a memo that vouches for a changed output (a bug, a disk's silent corruption): only
    # reading the file finds it
    table = archive.night_dir(night) / "pair" / "pairs.parquet"
    recorded = prov.sha256_file(table)
    _tamper(table, table.stat().st_size // 2, "in-place", "kept")
    memo_file = archive.root / ".skyrange" / "hashes" / f"{night}.json"
    memo = json.loads(memo_file.read_text())
    memo["files"][table.relative_to(archive.root).as_posix()] = [
        *prov.stat_key(table.stat()), recorded]
    memo_file.write_text(json.dumps(memo))
    prov._HASHES.clear()
    prov._STATES.clear()
    no_hash_memo.clear()
    assert main(["--archive", str(archive.root), "run", night, "--stage", "pair",
                 "--workers", "1", "--verify"]) == 0
    assert f"{night} pair: ran" in capsys.readouterr().out
    frames = len(list(archive.night_dir(night).glob("raw/*/*.fits")))
    assert no_hash_memo.count("pairs.parquet") >= 1
    assert sum(name.endswith(".fits") for name in no_hash_memo) >= frames
    assert prov.sha256_file(table) == _record(archive, night, "pair")["outputs"][0]["sha256"]


# --- 3. one writer per night ---------------------------------------------------------------------

_HOLD = """
import sys, time
from pipelines.locks import night_lock
from schemas import Archive
with night_lock(Archive(sys.argv[1]), sys.argv[2], "test"):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_second_writer_is_refused_with_the_holder_named(small_night_copy):
    archive, night = small_night_copy
    errors = []

    def second():  # another thread of this process is another writer too
        try:
            with night_lock(archive, night, "run"):
                pass
        except NightLocked as exc:
            errors.append(str(exc))

    with night_lock(archive, night, "merge"):
        t = threading.Thread(target=second)
        t.start()
        t.join()
    (message,) = errors
    assert f"pid {os.getpid()} " in message and "(merge)" in message and night in message
    with night_lock(archive, night, "run"):  # released
        pass


def test_the_lock_of_a_killed_holder_is_released(small_night_copy):
    archive, night = small_night_copy
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(archive.root), night],
                            stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(NightLocked, match=f"pid {proc.pid} "), \
                night_lock(archive, night, "run"):
            pass
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    with night_lock(archive, night, "run"):
        pass


def test_readers_need_no_lock(small_night_copy, capsys):
    archive, night = small_night_copy
    with night_lock(archive, night, "run"):
        assert main(["--archive", str(archive.root), "nights"]) == 0
    assert night in capsys.readouterr().out


def test_two_runs_of_one_night_started_together_one_runs_one_is_refused(small_night_copy):
    archive, night = small_night_copy
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "pipelines.cli", "--archive", str(archive.root), "run", night,
           "--workers", "1"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env) for _ in range(2)]
    done = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 1], done
    (refused_out, _), = [d for p, d in zip(procs, done, strict=True) if p.returncode == 1]
    (winner,) = [p for p in procs if p.returncode == 0]
    (line,) = [x for x in refused_out.splitlines() if "FAILED" in x]
    assert f"is being written by pid {winner.pid} " in line and "(run)" in line
    assert "Traceback" not in refused_out
    t0 = time.time()
    assert all(a.ok for a in audit_night(archive, night)), "outputs do not audit clean"
    assert time.time() - t0 < 120


# --- links inside a copied archive (review findings) ------------------------------------------

def test_a_lock_file_that_is_a_link_is_refused_and_its_target_kept(small_night_copy, tmp_path,
                                                                   capsys):
    archive, night = small_night_copy
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    locks = archive.root / ".skyrange" / "locks"
    locks.mkdir(parents=True)
    (locks / f"{night}.lock").symlink_to(victim)
    code = main(["--archive", str(archive.root), "run", night, "--stage", "pair",
                 "--workers", "1"])
    out = capsys.readouterr()
    assert code != 0 and victim.read_text() == "precious"
    assert "lock file" in out.out + out.err and "Traceback" not in out.out + out.err


def test_a_state_folder_that_is_a_link_is_refused(small_night_copy, tmp_path):
    archive, night = small_night_copy
    outside = tmp_path / "outside"
    outside.mkdir()
    (archive.root / ".skyrange").symlink_to(outside)
    with pytest.raises(ContractError, match="symbolic link inside the archive"):
        archive.lock_path(night)
    assert list(outside.iterdir()) == []


def test_a_stage_folder_that_is_a_link_is_refused_and_nothing_outside_changes(
        small_night_copy, tmp_path):
    archive, night = small_night_copy
    home = tmp_path / "home"
    (home / "docs").mkdir(parents=True)
    (home / "docs" / ".draft.tmp").write_text("mine")
    (home / "pairs.parquet").write_text("mine too")
    archive.stage_dir(night, "pair").symlink_to(home)
    (report,) = run_nights(archive, [night], stages=[PairStage])
    assert report.error is not None and "symbolic link" in str(report.error)
    assert (home / "docs" / ".draft.tmp").read_text() == "mine"
    assert (home / "pairs.parquet").read_text() == "mine too"


@pytest.mark.parametrize("field, value", [("warnings", 5), ("git", "x"), ("params", [1])])
def test_a_record_with_a_malformed_field_is_refused_in_one_line(ran_copy, capsys, field,
                                                                 value):
    archive, night = ran_copy
    record = _record(archive, night, "pair")
    record[field] = value
    _write_record(archive, night, "pair", record)
    code = main(["--archive", str(archive.root), "run", night, "--stage", "pair",
                 "--workers", "1"])
    out = capsys.readouterr()
    assert code != 0 and "Traceback" not in out.out + out.err
    assert f"its {field} is not" in out.out + out.err


def test_a_night_named_twice_is_run_once(ran_copy, capsys):
    archive, night = ran_copy
    assert main(["--archive", str(archive.root), "run", night, night, "--stage", "pair",
                 "--workers", "1"]) == 0
