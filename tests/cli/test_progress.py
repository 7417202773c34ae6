"""Progress and messages as a CI log sees them: stderr through a pipe, -v/-q, rates of slow runs."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
import time

import pytest

from samllm.progress import counting_bar, iterate, progress_bar, rate_text
from samllm.synthetic import write_synthetic_highd

LINE = re.compile(r"^replay \(cv\): (\d+)/(\d+) \((\d+) %\) \[elapsed \d\d:\d\d, ETA [\d:?]+, (.+)\]$")


def samllm(*args, env=None, cwd=None):
    full = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "samllm", *map(str, args)],
        capture_output=True,
        text=True,
        env=full,
        cwd=cwd,
        timeout=300,
    )


def test_rate_text_never_prints_zero_per_second():
    assert rate_text(98, 2.0) == "49.0 predictions/s"
    assert rate_text(3, 30.0) == "10.00 s/prediction"  # 0.1 predictions/s would read "0.1 predictions/s"
    assert rate_text(1, 1400.0) == "1400.00 s/prediction"
    assert rate_text(2, 0.0) == "2 predictions in 0 s"
    assert rate_text(0, 5.0) == "n/a predictions/s"
    assert rate_text(1, 2.5, unit="recording") == "2.50 s/recording"


def test_log_mode_prints_whole_lines_with_done_total_rate_and_eta():
    buf = io.StringIO()  # not a TTY, like a CI log
    with counting_bar("work", unit="step", file=buf) as progress:
        progress(0, 4)
        for _ in range(4):
            time.sleep(0.02)
            progress(1, 4)
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue() and all(lines)
    assert lines[0].startswith("work: 0/")
    assert re.match(r"^work: 4/4 \(100 %\) \[elapsed 00:00, ETA 00:00, \d+\.\d steps/s\]$", lines[-1]), lines[
        -1
    ]
    assert len(lines) <= 3  # the default interval (15 s) holds back the lines in between


def test_log_mode_ticks_during_one_long_step():
    # One batch can take minutes (an LLM on a CPU): lines keep coming without an update.
    buf = io.StringIO()
    bar = progress_bar("slow", total=2, unit="prediction", file=buf, interval=0.25)
    time.sleep(2.3)
    bar.update(1)
    bar.close()
    lines = buf.getvalue().splitlines()
    # A line per tick; repeats of the very same text (the same whole second) are printed once.
    assert [line.split(", ETA")[0] for line in lines[:3]] == [
        f"slow: 0/2 (0 %) [elapsed 00:0{s}" for s in range(3)
    ]
    assert lines[-1].startswith("slow: 1/2 (50 %)") and "s/prediction" in lines[-1], lines[-1]


def test_quiet_hides_bars():
    from samllm import progress

    buf = io.StringIO()
    progress.set_quiet(True)
    try:
        assert list(iterate(range(3), "q", total=3, file=buf)) == [0, 1, 2]
    finally:
        progress.set_quiet(False)
    assert buf.getvalue() == ""


@pytest.fixture(scope="module")
def one_recording(tmp_path_factory):
    return write_synthetic_highd(tmp_path_factory.mktemp("prog"), num_vehicles=40, num_frames=2000, seed=3)


def test_replay_through_a_pipe_prints_progress_lines(one_recording, tmp_path):
    out = tmp_path / "r.mcap"
    res = samllm(
        "replay",
        one_recording,
        out,
        "--predictor",
        "cv",
        "--batch-size",
        "2",
        env={"SAMLLM_PROGRESS_INTERVAL": "0"},
    )
    assert res.returncode == 0, res.stderr
    lines = [m for m in (LINE.match(x) for x in res.stderr.splitlines()) if m]
    assert lines, res.stderr
    last = lines[-1]
    assert last.group(1) == last.group(2) and int(last.group(1)) > 2 and last.group(3) == "100"
    assert re.match(r"^[\d.]+ (predictions/s|s/prediction)$", last.group(4))
    assert len(lines) >= 2  # every batch of 2 at interval 0
    assert " 0.0 predictions/s" not in res.stdout and re.search(r"\d+ predictions at \d+ stamps", res.stdout)


def test_quiet_and_verbose_flags(one_recording, tmp_path):
    out = tmp_path / "c"
    quiet = samllm("-q", "convert", one_recording, out, env={"SAMLLM_PROGRESS_INTERVAL": "0"})
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    loud = samllm("convert", one_recording, out)
    assert loud.returncode == 0 and re.search(r"^01: 40 agents, \d+ rows -> ", loud.stderr, re.M), loud.stderr
    bad = samllm("-q", "convert", tmp_path / "missing", out)
    assert bad.returncode == 2 and "no such file or folder" in bad.stderr  # errors still show


@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_llm_replay_prints_only_samllm_lines(one_recording, tiny_adapter, tmp_path):
    # transformers' own bars ("Loading weights ... it/s") and advisory warnings must not reach the log.
    res = samllm(
        "replay",
        one_recording,
        tmp_path / "r.mcap",
        "--predictor",
        "llm",
        "--adapter",
        tiny_adapter,
        "--limit",
        "2",
        "--dtype",
        "float32",
        env={"SAMLLM_PROGRESS_INTERVAL": "0"},
    )
    assert res.returncode == 0, res.stderr
    lines = res.stderr.splitlines()
    assert lines and all(line.startswith("replay (llm): ") for line in lines), res.stderr
    assert lines[-1].startswith("replay (llm): 2/2 (100 %)")
    assert "it/s" not in res.stderr and "%|" not in res.stderr


def test_predict_progress_knows_the_total_before_the_first_chunk():
    """`predict` off a terminal printed `0/?` lines until the first 64-sample chunk came back, then restarted
    its clock: the total must be known, and the clock started, once the samples are listed."""
    from samllm.predictors.ordering import predict_in_order

    calls = []

    class Slow:
        name = "slow"

        def predict(self, rows):
            calls.append(("predict", len(rows)))
            return [None] * len(rows)

    out = predict_in_order(Slow(), [{}] * 5, 2, lambda n, total: calls.append((n, total)))
    assert len(out) == 5
    assert calls == [(0, 5), ("predict", 2), (2, 5), ("predict", 2), (2, 5), ("predict", 1), (1, 5)]
    buf = io.StringIO()
    with counting_bar("predict (x)", unit="prediction", file=buf) as progress:
        progress(0, 5)
    assert buf.getvalue().splitlines()[-1].startswith("predict (x): 0/5 (0 %)")
