"""Every CLI command on every hostile input: exit 0 or 2, never a traceback, the message names the file,
no file outside the output path changes, no temporary file is left behind."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from samllm.cli.main import main
from tests.hostile.generate import generate

COMMANDS = {
    "info": lambda inp, out: ["info", str(inp)],
    "check": lambda inp, out: ["info", str(inp), "--check"],
    "convert": lambda inp, out: ["convert", str(inp), str(out / "conv")],
    "dataset": lambda inp, out: ["dataset", str(inp), str(out / "ds")],
    "stats": lambda inp, out: ["stats", str(inp)],
    "replay": lambda inp, out: ["replay", str(inp), str(out / "r.mcap"), "--predictor", "cv", "--limit", "5"],
}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, synthetic_recording):
    root = tmp_path_factory.mktemp("hostile")
    cases = generate(root / "in", synthetic_recording)
    assert all(
        sum(p.stat().st_size for p in (c.parent.rglob("*") if c.parent != root / "in" else [c])) < 1_000_000
        for c in cases.values()
        if c.exists()
    )
    return root, cases


def tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


CASES = [
    "header-spaces",
    "header-huge",
    "cr-only",
    "x-1e308",
    "framerate-0",
    "meta-not-utf8",
    "meta-huge-field",
    "id-mismatch",
    "gzip-bomb",
    "mcap-truncated",
    "mcap-empty",
    "mcap-magic",
    "rid-escape",
    "rid-absolute",
    "rid-not-string",
    "conv-framerate-0",
    "conv-bad-json",
    "frame-0",
    "frame-negative",
    "mcap-meta-not-json",
    "mcap-meta-rid-list",
    "mcap-meta-rid-escape",
    "mcap-schema-not-json",
    "mcap-zstd-bomb",
    "mcap-lz4-liar",
]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_on_every_hostile_input(inputs, tmp_path, capsys, monkeypatch, case, command):
    root, cases = inputs
    monkeypatch.setenv("SAMLLM_MAX_DECOMPRESSED_BYTES", str(64 << 20))  # genuine inputs inflate to ~21 MB
    inp = cases[case]
    out = tmp_path / "out"
    out.mkdir()
    before = tree(root)
    with pytest.raises(SystemExit) as exc:
        main(COMMANDS[command](inp, out))
    captured = capsys.readouterr()
    assert exc.value.code in (0, 2), (exc.value.code, captured.err[-500:])
    assert "Traceback" not in captured.err
    if exc.value.code == 2:
        line = [ln for ln in captured.err.splitlines() if ln.startswith("error:")]
        assert line and (inp.name in line[-1] or str(inp) in line[-1]), captured.err[-300:]
    assert tree(root) == before  # nothing outside OUTDIR changed (inputs included)
    assert not list(out.rglob(".*.tmp")) and not list(root.rglob(".*.tmp"))
    assert not Path("/tmp/samllm-escaped").exists()
