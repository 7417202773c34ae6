"""The documentation's commands run: every `sh` block of docs/tutorial.md, in order, in a fresh folder
(`samllm` as this interpreter's `python -m samllm`), and docs/cli.md is the CLI's own help."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def sh_blocks(path: Path) -> list[str]:
    return re.findall(r"```sh\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S)


def _run_blocks(blocks: list[str], tmp_path: Path) -> Path:
    """Run every command line of `blocks` in order in a fresh folder; returns the folder."""
    env = dict(os.environ, SAMLLM_PROGRESS_INTERVAL="60")
    bindir = tmp_path / "bin"
    bindir.mkdir()
    wrapper = bindir / "samllm"
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m samllm "$@"\n')
    wrapper.chmod(0o755)
    env["PATH"] = f"{bindir}{os.pathsep}{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    work = tmp_path / "work"
    work.mkdir()
    for block in blocks:
        for line in block.splitlines():
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            # a shell for the docs' own redirections (`> samllm.json`); the lines come only from this
            # repository's README.md and docs/tutorial.md, never from an input a user downloads
            r = subprocess.run(
                line, shell=True, cwd=work, env=env, capture_output=True, text=True, timeout=600
            )
            assert r.returncode == 0, f"{line}\n{r.stderr[-3000:]}"
    return work


@pytest.mark.slow
def test_the_tutorial_runs_as_written(tmp_path):
    pytest.importorskip("transformers")
    blocks = sh_blocks(ROOT / "docs" / "tutorial.md")
    assert len(blocks) >= 6
    work = _run_blocks(blocks, tmp_path)
    assert (work / "eval" / "report.md").is_file() and (work / "samllm.json").is_file()


@pytest.mark.slow
def test_the_readme_quickstart_runs_as_written(tmp_path):
    """The README's quickstart block (its first block, the two `make` commands, is what CI itself runs)."""
    pytest.importorskip("transformers")
    blocks = sh_blocks(ROOT / "README.md")
    assert blocks[0].lstrip().startswith("make demo") and "samllm convert sample out/" in blocks[1]
    work = _run_blocks(blocks[1:2], tmp_path)
    assert (work / "eval" / "report.md").is_file() and (work / "replay" / "01_llm.mcap").is_file()


def test_the_cli_reference_is_the_cli_s_own_help():
    # in a fresh interpreter: other tests register answer formats and the like, which the help would show
    r = subprocess.run(
        [sys.executable, "-m", "samllm.cli.reference"], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert (ROOT / "docs" / "cli.md").read_text(encoding="utf-8") == r.stdout, (
        "docs/cli.md is stale: regenerate it with `python -m samllm.cli.reference > docs/cli.md`"
    )
