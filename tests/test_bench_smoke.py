"""The benchmarks still run: every bench/ script parses its options, and the LLM speed table, the one the
issue-15 figures come from, runs end to end on the tiny test model (timings are never asserted here)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"
SCRIPTS = sorted(p.name for p in BENCH.glob("*.py"))
#: Modules of the benchmarks, not scripts: the speed table of llm.py, the reference decoder.
MODULES = ("llm_speed.py", "hf_reference.py")


def test_every_benchmark_is_listed_in_the_results():
    results = (BENCH / "RESULTS.md").read_text()
    assert len(SCRIPTS) >= 10
    missing = [s for s in SCRIPTS if s not in MODULES and s.removesuffix(".py") not in results]
    assert not missing, f"benchmarks with no section in bench/RESULTS.md: {missing}"


@pytest.mark.parametrize("script", SCRIPTS)
def test_benchmark_parses_its_options(script):
    r = subprocess.run(
        [sys.executable, str(BENCH / script), "--help"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr[-2000:]
    if script not in MODULES:
        assert "usage" in r.stdout.lower()


def test_llm_speed_table_runs_on_the_tiny_model(tmp_path, monkeypatch):
    pytest.importorskip("torch")
    pytest.importorskip("transformers")
    from llm_fixtures import sample_rows

    from samllm.models import TINY_MODEL

    monkeypatch.syspath_prepend(str(BENCH))
    from llm_speed import print_speed, speed_table

    res = speed_table(
        "none",
        sample_rows(3),
        tmp_path,
        batch_size=2,
        dtype="float32",
        batch1=1,
        int8=False,
        model=TINY_MODEL,
        format="sam",
        max_new_tokens=6,
    )
    runs = res["runs"]
    assert res["samples"] == 3 and res["dtype"] == "float32"
    for name in ("plain", "prefix cache", "buffer cache", "packed weights", "all (default)"):
        assert runs[name]["n"] == 3
        assert runs[name]["same_text"] == 3, name  # float32: the exact variants answer as the plain loop
    assert runs["batch 1 all"]["n"] == 1
    print_speed(res)


@pytest.mark.parametrize("kind", ["csv", "txt"])
def test_ngsim_read_runs_on_a_tiny_file(tmp_path, kind):
    r = subprocess.run(
        [
            sys.executable,
            str(BENCH / "ngsim_read.py"),
            "--rows",
            "3000",
            "--kind",
            kind,
            "--workdir",
            tmp_path,
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"file: {kind}, 3000 rows" in r.stdout
    for step in ("pandas.read_csv (baseline)", "samllm parse (columns)", "samllm reader (Recordings)"):
        assert step in r.stdout
