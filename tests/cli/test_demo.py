"""`samllm demo` (the main job as one command), `python -m samllm`, and the demo from an installed wheel."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: What a wheel build must not see: the checkout's git data, environments and outputs (.gitignore).
_NOT_SOURCE = (".git", ".venv", "data", "build", "dist", "out", "*-out", "*.egg-info", "__pycache__")
_NOT_SOURCE += ("node_modules", ".mypy_cache", ".typecheck", ".hypothesis", ".pytest_cache", ".ruff_cache")


def run(*args, cwd=None, env=None, timeout=900, exe=None):
    cmd = [exe or sys.executable, "-m", "samllm", *map(str, args)]
    return subprocess.run(
        cmd, capture_output=True, text=True, cwd=cwd, env={**os.environ, **(env or {})}, timeout=timeout
    )


def test_python_m_samllm_help():
    res = run("--help")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("Usage: samllm [OPTIONS] COMMAND") and " demo " in res.stdout
    assert "-v, --verbose" in res.stdout and "-q, --quiet" in res.stdout
    bad = run("no-such-command")
    assert bad.returncode == 2 and "No such command 'no-such-command'" in bad.stderr


def test_sample_is_package_data():
    from samllm.embedded_sample import sample_dir

    folder = sample_dir()
    names = {p.name for p in folder.iterdir()}
    assert {"01_tracks.csv.gz", "02_tracksMeta.csv.gz", "01_simulation.json"} <= names
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert (
        '"samllm.sample" = "sample"' in pyproject
        and '"samllm.sample" = ["*.csv.gz", "*.json", "*.md"]' in pyproject
    )


@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_demo_with_the_baselines(tmp_path):
    out = tmp_path / "d"
    res = run(
        "demo", out, "--limit", "2", "--predictor", "cv", "--no-plots", env={"SAMLLM_PROGRESS_INTERVAL": "0"}
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert sorted(p.name for p in (out / "replay").iterdir()) == ["01_cv.mcap", "02_cv.mcap"]
    assert (out / "converted" / "01.mcap").is_file() and (out / "dataset" / "samples.parquet").is_file()
    report = json.loads((out / "eval" / "report.json").read_text())
    assert [r["predictor"] for r in report] == ["cv"] and report[0]["samples"] == 4  # 2 per recording
    summary = json.loads((out / "demo.json").read_text())
    assert summary["limit"] == 2 and summary["predictors"] == ["cv"]
    assert [s["step"] for s in summary["steps"]] == [
        "convert",
        "check",
        "check",
        "dataset",
        "replay",
        "replay",
        "evaluate",
    ]
    assert "$ samllm replay" in res.stderr and "replay (cv): 2/2 (100 %)" in res.stderr
    # A rerun replaces its own outputs ...
    again = run("demo", out, "--limit", "1", "--predictor", "ca", "--no-plots")
    assert again.returncode == 0, again.stderr[-3000:]
    assert sorted(p.name for p in (out / "replay").iterdir()) == ["01_ca.mcap", "02_ca.mcap"]
    # ... but never a folder holding someone else's files.
    (out / "notes.txt").write_text("mine")
    refused = run("demo", out, "--limit", "1", "--predictor", "ca")
    assert (
        refused.returncode == 2
        and "notes.txt" in refused.stderr
        and (out / "notes.txt").read_text() == "mine"
    )
    assert (out / "replay" / "01_ca.mcap").is_file()


def test_demo_forwards_llm_options_and_refuses_them_without_the_llm(tmp_path, monkeypatch):
    """--adapter/--device/--dtype/--threads go to the LLM's replays only; without the llm predictor they
    are a usage error (exit 2), not ignored."""
    from click.testing import CliRunner

    import samllm.cli.demo_cmd as demo_cmd
    from samllm.cli.main import cli

    calls: list[list[str]] = []

    def fake_run(args):
        calls.append(args)
        if args[0] == "convert":  # what the real step writes, so the replays are planned
            Path(args[2]).mkdir(parents=True)
            (Path(args[2]) / "01.mcap").write_bytes(b"")

    monkeypatch.setattr(demo_cmd, "_run", fake_run)
    monkeypatch.setattr(demo_cmd, "_require_llm_extra", lambda: None)
    args = ["demo", str(tmp_path / "d"), "--limit", "1", "--no-plots", "-p", "llm", "-p", "cv"]
    r = CliRunner().invoke(cli, [*args, "--dtype", "float32", "--threads", "2", "--adapter", "adapters/x"])
    assert r.exit_code == 0, r.output
    replays = [c for c in calls if c[0] == "replay"]
    llm = [c for c in replays if c[c.index("--predictor") + 1] == "llm"]
    cv = [c for c in replays if c[c.index("--predictor") + 1] == "cv"]
    assert llm and all(
        c[-6:] == ["--adapter", "adapters/x", "--dtype", "float32", "--threads", "2"] for c in llm
    )
    assert cv and all("--dtype" not in c for c in cv)
    r = CliRunner().invoke(cli, ["demo", str(tmp_path / "e"), "-p", "cv", "--dtype", "float32"])
    assert r.exit_code == 2 and "an LLM option" in r.output


@pytest.mark.slow
def test_demo_from_an_installed_wheel(tmp_path):
    """Build the wheel, install it (no deps) into a fresh venv that borrows this venv's dependencies, run
    `samllm demo --limit 2` outside the source tree: the sample and the adapter must come from the wheel.

    Built from a copy of the tree without its ignored outputs: setuptools works in the source's build/,
    which a killed earlier run leaves half-written (pip then fails with 'File exists')."""
    wheels = tmp_path / "wheels"
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*_NOT_SOURCE))
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr
    wheel = next(wheels.glob("samllm-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    # Only the dependencies: a .pth naming this venv's site-packages (its own .pth files, among them the
    # editable samllm's finder, are not processed from there).
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    inst = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert inst.returncode == 0, inst.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run(
        [
            py,
            "-c",
            "import samllm.embedded_sample as e, samllm; print(samllm.__file__); print(e.sample_dir())",
        ],
        capture_output=True,
        text=True,
        cwd=work,
        check=True,
    )
    mod, sample = where.stdout.split()
    assert str(ROOT) not in mod and str(ROOT) not in sample and sample.endswith("samllm/sample")
    res = run("demo", "out", "--limit", "2", "--no-plots", cwd=work, exe=str(py), timeout=3000)
    assert res.returncode == 0, res.stderr[-4000:]
    report = json.loads((work / "out" / "eval" / "report.json").read_text())
    assert sorted(r["predictor"] for r in report) == ["ca", "cv", "llm"]
    assert all(r["samples"] == 4 for r in report)
    llm = next(r for r in report if r["predictor"] == "llm")
    assert llm["parse_failures"] == 0
