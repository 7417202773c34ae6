"""The CLI reference (docs/cli.md), generated from the click commands themselves:
`python -m samllm.cli.reference > docs/cli.md` (tests/test_docs.py keeps the file equal to it)."""

from __future__ import annotations

import click


def _help(cmd: click.Command, name: str, parent: click.Context | None) -> str:
    # the same help option names as the real command line (`-h, --help`), inherited from the root context:
    # click caches a command's help option, so a context without them printed `--help` or `-h, --help`
    # depending on what ran before
    ctx = click.Context(cmd, info_name=name, parent=parent, terminal_width=100, max_content_width=100)
    return cmd.get_help(ctx)


def markdown() -> str:
    """Every command's --help, in name order, under one heading each."""
    from samllm.cli.main import cli

    root = click.Context(
        cli, info_name="samllm", terminal_width=100, max_content_width=100, **(cli.context_settings or {})
    )
    out = [
        "# CLI reference",
        "",
        "Generated from the commands' own `--help` by `python -m samllm.cli.reference > docs/cli.md`;",
        "edit the commands, not this page.",
        "",
        "## samllm",
        "",
        "```text",
        cli.get_help(root),
        "```",
    ]
    for name in cli.list_commands(root):
        cmd = cli.get_command(root, name)
        assert cmd is not None
        subs = sorted(cmd.commands.items()) if isinstance(cmd, click.Group) else [(None, cmd)]
        for sub_name, sub in subs:
            title = f"samllm {name} {sub_name}" if sub_name else f"samllm {name}"
            parent = (
                click.Context(cmd, info_name=name, parent=root, help_option_names=root.help_option_names)
                if sub_name
                else root
            )
            out += ["", f"## {title}", "", "```text", _help(sub, sub_name or name, parent), "```"]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
