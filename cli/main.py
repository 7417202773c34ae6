"""`samllm` entry point: a click group whose subcommands live one per module in samllm.cli."""

from __future__ import annotations

import importlib
import signal
import sys
import threading

import click

from samllm.errors import SamllmError

# name -> "module:attribute"; modules are imported lazily so `samllm convert` never imports torch.
COMMANDS: dict[str, str] = {
    "convert": "samllm.cli.convert_cmd:convert",
    "demo": "samllm.cli.demo_cmd:demo",
    "info": "samllm.cli.info_cmd:info",
    "layout": "samllm.cli.layout_cmd:layout_cmd",
    "schema": "samllm.cli.schema_cmd:schema_cmd",
    "simulate": "samllm.cli.simulate_cmd:simulate",
    "stats": "samllm.cli.stats_cmd:stats",
    "finetune": "samllm.cli.finetune_cmd:finetune",
    "predict": "samllm.cli.predict_cmd:predict",
    "dataset": "samllm.cli.dataset_cmd:dataset",
    "replay": "samllm.cli.replay_cmd:replay_cmd",
    "evaluate": "samllm.cli.evaluate_cmd:evaluate_cmd",
    "import": "samllm.cli.interchange_cmd:import_group",
    "export": "samllm.cli.interchange_cmd:export_group",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        target = COMMANDS.get(name)
        if target is None:
            return None
        module, attr = target.split(":")
        from samllm.cli.examples import add_epilog

        return _with_verbosity(add_epilog(name, getattr(importlib.import_module(module), attr)))


def _verbosity_callback(ctx: click.Context, param: click.Parameter, value: int) -> None:
    """-v/-q after the subcommand count with those before it (`samllm replay ... -q` = `samllm -q replay`)."""
    if not value:
        return
    from samllm import log

    meta = ctx.find_root().meta
    sign = 1 if param.name == "sub_verbose" else -1
    meta["samllm.verbosity"] = meta.get("samllm.verbosity", 0) + sign * value
    log.configure(meta["samllm.verbosity"])


def _with_verbosity(cmd: click.Command) -> click.Command:
    """Give `cmd` (and a group's subcommands) the group's -v/--verbose and -q/--quiet, once."""
    if isinstance(cmd, click.Group):
        for sub in cmd.commands.values():
            _with_verbosity(sub)
        return cmd
    if any(p.name == "sub_verbose" for p in cmd.params):
        return cmd
    taken = {o for p in cmd.params for o in p.opts}
    for name, opts, text in (
        ("sub_verbose", ["-v", "--verbose"], "More messages (as before the command)."),
        ("sub_quiet", ["-q", "--quiet"], "Fewer messages (as before the command)."),
    ):
        free = [o for o in opts if o not in taken]
        if free:
            cmd.params.append(
                click.Option(
                    [name, *free], count=True, expose_value=False, callback=_verbosity_callback, help=text
                )
            )
    return cmd


@click.group(
    cls=LazyGroup,
    context_settings={"help_option_names": ["-h", "--help"]},
    epilog="Example: samllm demo demo-out --limit 4  (the main job on the embedded sample)",
)
@click.version_option(package_name="samllm", help="Print the version and exit.")
@click.option(
    "-v",
    "--verbose",
    count=True,
    help="More messages: -v debug lines, -vv also transformers' and torch's logs and warnings.",
)
@click.option(
    "-q", "--quiet", count=True, help="Fewer messages: -q hides progress and notes, -qq warnings too."
)
def cli(verbose: int = 0, quiet: int = 0) -> None:
    """samllm: convert driving logs into one schema, predict lane changes with an LLM, replay and evaluate.

    Exit codes: 0 success, 1 a quality gate failed, 2 bad usage or bad input (the message names the file,
    line and column), 130 interrupted.

    Progress goes to stderr: a bar on a terminal, otherwise (CI logs, pipes) one line every
    $SAMLLM_PROGRESS_INTERVAL seconds (default 15) with done/total, rate and ETA.
    """
    from samllm import log

    click.get_current_context().meta["samllm.verbosity"] = verbose - quiet
    log.configure(verbose - quiet)


def os_error_text(exc: OSError) -> str:
    """'no space left on device: PATH' and the like, from an OSError."""
    import errno

    reason = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc)).lower()
    path = exc.filename if exc.filename is not None else ""
    return f"{reason}: {path}" if path else reason


_interrupted = threading.Event()


def _terminate(signum, frame) -> None:  # noqa: ARG001
    # SIGTERM (a scheduler, `kill`) unwinds like Ctrl-C, so temporary outputs are removed on the way out.
    # The flag remembers it: an interrupt inside a library's import can surface as another exception type.
    _interrupted.set()
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> None:
    handled = threading.current_thread() is threading.main_thread()
    previous = {}
    if handled:
        for signum in (signal.SIGTERM, signal.SIGINT):
            previous[signum] = signal.signal(signum, _terminate)
    try:
        _run(argv)
    finally:
        if handled:
            _after_the_work(previous if argv is not None else {})


def _after_the_work(previous: dict) -> None:
    # The work is committed. Run as a program (argv None), a signal from here on lands in interpreter
    # shutdown (threading joining threads) and would print 'Exception ignored in threading' with a
    # traceback: flush what was printed, then let the signal's default action end the process (exit status
    # -SIG), as for any finished program. Called in-process with argv, the caller's handlers come back.
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, RuntimeError):
            pass
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, previous.get(signum, signal.SIG_DFL))


def _run(argv: list[str] | None) -> None:
    try:
        cli.main(args=argv, prog_name="samllm", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("interrupted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(2 if exc.exit_code == 2 else exc.exit_code)
    except SamllmError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except OSError as exc:  # a full disk, a read-only folder, a vanished file: the path and the reason
        click.echo(f"error: {os_error_text(exc)}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        click.echo("interrupted", err=True)
        sys.exit(130)
    except Exception:
        if _interrupted.is_set():  # whatever the interrupt broke on its way out
            click.echo("interrupted", err=True)
            sys.exit(130)
        raise
    sys.exit(0)


if __name__ == "__main__":
    main()
