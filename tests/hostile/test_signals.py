"""Interrupted runs: SIGINT, SIGTERM and SIGKILL at several points of convert, dataset and replay (cv).
After each, the output is the previous result or absent, and a rerun succeeds and leaves no leftovers."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from samllm.synthetic import write_synthetic_highd

pytestmark = pytest.mark.slow


def cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "from samllm.cli.main import main; main()", *args]


def digest(path: Path) -> str | None:
    if not path.exists():
        return None
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(path.parent)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def complete(mcap: Path) -> None:
    """A replay output that reads back whole (summary, CRCs, every message decodes)."""
    from samllm.store.mcap_reader import open_reader

    with open(mcap, "rb") as fh:
        reader = open_reader(fh)
        assert sum(1 for _ in reader.iter_messages()) > 0


def leftovers(folder: Path) -> list[str]:
    return sorted(str(p) for p in folder.rglob(".*.tmp"))


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("sig")
    write_synthetic_highd(
        folder, recording_id=1, num_vehicles=200, num_frames=9000, lane_change_share=0.4, seed=5
    )
    return folder / "01"


JOBS = {
    "convert": lambda raw, out: (cli("convert", str(raw), str(out)), [out / "01", out / "01.mcap"]),
    "dataset": lambda raw, out: (cli("dataset", str(raw), str(out / "ds")), [out / "ds"]),
    "replay": lambda raw, out: (
        cli("replay", str(raw), str(out / "r.mcap"), "--predictor", "cv", "--mode", "stream"),
        [out / "r.mcap"],
    ),
}


@pytest.mark.parametrize("job", sorted(JOBS))
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_interrupted_run_leaves_the_previous_result_or_nothing(raw, tmp_path, job, sig):
    out = tmp_path / "out"
    cmd, outputs = JOBS[job](raw, out)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)  # the previous result
    full = time.perf_counter() - t0
    before = [digest(p) for p in outputs]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import samllm.cli.main"], check=True)
    start = time.perf_counter() - t0  # interpreter start and imports: not samllm's work yet
    for frac in (0.3, 0.6, 0.9):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(start + max(full - start, 0.0) * frac)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        # 130: interrupted; 0 or -SIG: the signal came after the work was done (at interpreter exit).
        if sig != signal.SIGKILL:
            assert proc.returncode in (0, 130, -sig), err.decode()[-500:]
            assert b"Traceback" not in err
        now = [digest(p) for p in outputs]
        if job == "replay" and now != before:  # the run finished before the signal: a new, complete result
            complete(outputs[0])
        else:
            assert now == before, (frac, proc.returncode, err.decode()[-300:])
    subprocess.run(cmd, check=True, capture_output=True)
    if job != "replay":  # a replay records its own timing, so only its existence is compared
        assert [digest(p) for p in outputs] == before
    assert all(p.exists() for p in outputs) and leftovers(out) == []


def test_stale_leftovers_of_a_dead_writer_are_removed(tmp_path):
    from samllm.store.atomic import atomic_file

    target = tmp_path / "x.json"
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = tmp_path / f".x.json.{int(dead.stdout)}.abc.tmp"
    live = tmp_path / f".x.json.{proc.pid}.abc.tmp"
    stale.write_text("half")
    live.write_text("being written")
    with atomic_file(target) as tmp:
        tmp.write_text("{}")
    proc.kill()
    assert not stale.exists() and live.exists() and target.read_text() == "{}"
    os.unlink(live)


def test_concurrent_predict_runs_to_one_output_leave_a_whole_table(raw, tmp_path):
    import pyarrow.parquet as pq

    ds = tmp_path / "ds"
    subprocess.run(cli("dataset", str(raw), str(ds)), check=True, capture_output=True)
    out = tmp_path / "p.parquet"
    procs = [
        subprocess.Popen(
            cli("predict", str(ds), "--predictor", p, "--split", "all", "--out", str(out)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for p in ("cv", "ca", "cv", "ca")
    ]
    assert [p.wait(timeout=120) for p in procs] == [0, 0, 0, 0]
    table = pq.read_table(out)
    assert table.num_rows == pq.read_table(ds / "samples.parquet").num_rows
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_after_the_work_ends_the_process_without_a_traceback(sig):
    # Seen in a clean-clone CI run: the signal landed while the interpreter joined threads at exit, and
    # samllm's handler raised KeyboardInterrupt there ('Exception ignored in threading' + traceback).
    code = (
        "import os, signal, threading, time\n"
        "from samllm.cli.main import main\n"
        "def late():\n"
        f"    time.sleep(0.5); os.kill(os.getpid(), {int(sig)}); time.sleep(1)\n"
        "threading.Thread(target=late).start()\n"
        "main()\n"
    )
    r = subprocess.run([sys.executable, "-c", code, "--help"], capture_output=True, timeout=60)
    assert r.returncode in (0, -sig), r.stderr.decode()[-500:]
    assert b"Traceback" not in r.stderr, r.stderr.decode()[-500:]
    assert b"Usage" in r.stdout  # what was printed before the signal is not lost
