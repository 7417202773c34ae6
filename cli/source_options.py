"""The options the registered input sources declare (samllm.source_api.SourceOption), as click options of
the commands that read inputs: added when the command parses or prints its help, so an installed source's
options appear without any command naming it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from samllm.cli.types import between

#: Source options go just before the first of these parameters a command has (its engine options, else
#: the -v/-q and --help every command gets), in source order.
ANCHORS = ("engine_name", "sub_verbose", "help")


def _click_type(opt: Any) -> Any:
    if opt.type == "int":
        return click.IntRange(opt.minimum, opt.maximum, min_open=opt.min_open)
    if opt.type == "float":
        return between(opt.minimum, opt.maximum, min_open=opt.min_open)
    if opt.type == "path":
        return click.Path(path_type=Path)
    if opt.type == "file":
        return click.Path(path_type=Path, dir_okay=False)
    if opt.type == "choice":
        return click.Choice(list(opt.choices))
    return click.STRING


def to_click(opt: Any) -> click.Option:
    """The click option of one SourceOption (its parameter name is the option's key)."""
    if opt.type == "flag":
        return click.Option([opt.flag, opt.key], is_flag=True, default=bool(opt.default), help=opt.help)
    default = opt.default if not opt.multiple else tuple(opt.default or ())
    return click.Option(
        [opt.flag, opt.key],
        type=_click_type(opt),
        multiple=opt.multiple,
        default=default,
        show_default=opt.show_default,
        metavar=opt.metavar,
        help=opt.help,
    )


class SourceOptionsCommand(click.Command):
    """A click command that also takes every registered source's options (before its engine options); the
    callback gets them as keyword arguments by key, for samllm.sources.source_options."""

    def get_params(self, ctx: click.Context) -> list[click.Parameter]:
        from samllm.errors import SourceError
        from samllm.sources import all_options

        params = super().get_params(ctx)
        taken = {o for p in params for o in (*p.opts, *p.secondary_opts)}
        extra = []
        for opt, _names in all_options():
            if opt.flag in taken or opt.key in {p.name for p in params}:
                raise SourceError(
                    f"an input source declares {opt.flag} ({opt.key}), an option of the command"
                )
            extra.append(to_click(opt))
        names = [p.name for p in params]
        at = next((names.index(a) for a in ANCHORS if a in names), len(params))
        return params[:at] + extra + params[at:]


def given(values: dict[str, Any]) -> set[str]:
    """The keys of `values` set on the command line or from the environment (not left at their default)."""
    ctx = click.get_current_context()
    defaults = (click.core.ParameterSource.DEFAULT, click.core.ParameterSource.DEFAULT_MAP, None)
    return {k for k in values if ctx.get_parameter_source(k) not in defaults}
