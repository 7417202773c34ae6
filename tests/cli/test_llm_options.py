"""`samllm predict` and `samllm replay` take the same LLM options with the same defaults (cli/llm_options.py),
and replay hands them to the predictor (it lacked --format/--retries/--no-constrain/--model/--threads and
generated with another batch size)."""

from __future__ import annotations

from click.testing import CliRunner

from samllm.cli.main import cli


def _llm_params(command) -> dict:
    from samllm.cli.llm_options import LLM_KEYS
    from samllm.cli.speed_options import SPEED_KEYS

    keys = set(LLM_KEYS) | set(SPEED_KEYS)
    return {p.name: (p.opts, p.default) for p in command.params if p.name in keys}


def test_predict_and_replay_declare_the_same_llm_options():
    import click

    ctx = click.Context(cli)
    predict, replay = cli.get_command(ctx, "predict"), cli.get_command(ctx, "replay")
    a, b = _llm_params(predict), _llm_params(replay)
    assert a == b
    assert {"fmt", "retries", "constrain", "model", "threads", "batch_size"} <= set(b)
    assert b["batch_size"][1] == 8


def test_replay_passes_the_llm_options_to_the_predictor(tmp_path, monkeypatch):
    import samllm.engine.replay as engine_replay

    got: dict = {}

    def fake_run_replays(engine, plan, name, opts, mode, every, batch_size, limit, progress=None, **kw):
        got.update(opts, name=name, batch_size_call=batch_size)
        raise SystemExit(0)

    monkeypatch.setattr(engine_replay, "run_replays", fake_run_replays)
    log = tmp_path / "01.mcap"
    log.write_bytes(b"")
    args = ["replay", str(log), str(tmp_path / "out.mcap"), "--format", "sam", "--retries", "0"]
    args += ["--no-constrain", "--model", "tiny-random-llama", "--threads", "1", "--batch-size", "4"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert got["name"] == "llm" and got["format"] == "sam" and got["retries"] == 0
    assert got["constrain"] is False and got["model"] == "tiny-random-llama" and got["threads"] == 1
    assert got["batch_size"] == 4 and got["batch_size_call"] == 4
    assert got["prefix_cache"] is True and got["pack_weights"] is True


def test_replay_with_a_baseline_gets_no_llm_options(tmp_path, monkeypatch):
    import samllm.engine.replay as engine_replay

    got: dict = {}

    def fake_run_replays(engine, plan, name, opts, *rest, **kw):
        got.update(opts=opts)
        raise SystemExit(0)

    monkeypatch.setattr(engine_replay, "run_replays", fake_run_replays)
    log = tmp_path / "01.mcap"
    log.write_bytes(b"")
    r = CliRunner().invoke(cli, ["replay", str(log), str(tmp_path / "o.mcap"), "--predictor", "cv"])
    assert r.exit_code == 0, r.output
    assert got["opts"] == {}
    # an LLM option with a baseline is a usage error (it used to be ignored: exit 0)
    got.clear()
    for extra in (["--adapter", "/nonexistent"], ["--no-prefix-cache"], ["--format", "sam"]):
        r = CliRunner().invoke(cli, ["replay", str(log), str(tmp_path / "o.mcap"), "-p", "cv", *extra])
        assert r.exit_code == 2 and "not read by --predictor cv" in r.output, r.output
    assert got == {}


def test_verbosity_options_after_the_subcommand(monkeypatch):
    """-q/-v work after the subcommand as before it (they were refused there), and add up."""
    from samllm import log

    seen: list[int] = []
    monkeypatch.setattr(log, "configure", lambda v=0, stream=None: seen.append(v))
    r = CliRunner().invoke(cli, ["-v", "schema", "-q", "-q"])
    assert r.exit_code == 0, r.output
    assert seen == [1, -1]
    seen.clear()
    assert CliRunner().invoke(cli, ["schema", "--verbose"]).exit_code == 0 and seen == [0, 1]
