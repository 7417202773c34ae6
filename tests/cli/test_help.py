"""`--help` that teaches: every option of every command has help text, every command an example epilog."""

from __future__ import annotations

import click
import pytest

from samllm.cli.main import cli


def walk(group: click.Group, prefix: tuple[str, ...] = ()):
    ctx = click.Context(group, info_name="samllm")
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        yield (*prefix, name), cmd
        if isinstance(cmd, click.Group):
            yield from walk(cmd, (*prefix, name))


COMMANDS = list(walk(cli))


def test_the_tree_is_walked():
    names = {" ".join(path) for path, _ in COMMANDS}
    assert {"convert", "demo", "replay", "evaluate", "finetune", "predict", "import", "export"} <= names
    assert len(COMMANDS) >= 14


@pytest.mark.parametrize("path,cmd", COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_every_option_has_help(path, cmd):
    missing = [p.opts[0] for p in cmd.params if isinstance(p, click.Option) and not (p.help or "").strip()]
    assert missing == [], f"samllm {' '.join(path)}: options without help text: {missing}"
    assert (cmd.help or "").strip(), f"samllm {' '.join(path)} has no description"


@pytest.mark.parametrize("path,cmd", COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_every_command_has_an_example(path, cmd):
    if isinstance(cmd, click.Group):
        return  # a group's subcommands carry the examples
    assert "samllm " + " ".join(path) in (cmd.epilog or ""), f"samllm {' '.join(path)}: no example epilog"


def test_root_options_have_help():
    missing = [p.opts[0] for p in cli.params if isinstance(p, click.Option) and not (p.help or "").strip()]
    assert missing == []
