"""Logging for the command line: `-v`/`-q` levels, warnings as one-line messages, third-party noise off.

samllm's own messages go through the `samllm` logger (`logging.getLogger("samllm.<module>")`) to stderr.
transformers, huggingface_hub, torch and peft are quiet unless `-vv`: their progress bars (weight loading,
downloads) and advisory warnings would otherwise interleave with samllm's progress lines.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings

#: Packages whose bars, logs and Python warnings are hidden at the default verbosity.
NOISY = ("transformers", "huggingface_hub", "torch", "peft", "accelerate", "tokenizers", "safetensors")

_HANDLER_NAME = "samllm-cli"


class _Format(logging.Formatter):
    """'message' for INFO, 'warning: message' / 'error: message' above, 'debug: name: message' below."""

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.exc_info and record.levelno >= logging.ERROR:
            msg += "\n" + self.formatException(record.exc_info)
        if record.levelno == logging.INFO:
            return msg
        if record.levelno < logging.INFO:
            return f"debug: {record.name}: {msg}"
        return f"{record.levelname.lower()}: {msg}"


class _Handler(logging.StreamHandler):
    """Writes through tqdm.write, so a message on a terminal does not tear a progress bar in two."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=self.stream)
            self.flush()
        except Exception:  # noqa: BLE001 - logging must never raise
            self.handleError(record)

    def handleError(self, record: logging.LogRecord) -> None:
        # logging's default prints "--- Logging error ---" and a traceback; a message that cannot be written
        # (stderr closed, or a signal arriving in the middle of a write: "reentrant call") is dropped instead.
        pass


def level_for(verbosity: int) -> int:
    """The samllm logger's level for a verbosity (-q = -1, default 0, -v = 1): ERROR, WARNING, INFO, DEBUG."""
    if verbosity <= -2:
        return logging.ERROR
    if verbosity == -1:
        return logging.WARNING
    if verbosity == 0:
        return logging.INFO
    return logging.DEBUG


def quiet_third_party(verbose: bool = False) -> None:
    """Silence (or, with verbose, let through) transformers' and huggingface_hub's bars and warnings.

    Environment variables are set before those packages are imported (the CLI imports them lazily), so
    their own defaults pick them up; already imported ones are switched through their APIs as well.
    """
    if verbose:
        return
    os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
    os.environ.setdefault("TRANSFORMERS_NO_ADVISORY_WARNINGS", "1")
    os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")  # its fork warning
    for name in NOISY:
        logging.getLogger(name).setLevel(logging.ERROR)
    if "transformers" in sys.modules:
        try:
            from transformers.utils import logging as tlog

            tlog.set_verbosity_error()
            tlog.disable_progress_bar()
        except Exception:  # noqa: BLE001 - an old or odd transformers only means noisier output
            pass
    if "huggingface_hub" in sys.modules:
        try:
            from huggingface_hub.utils import disable_progress_bars

            disable_progress_bars()
        except Exception:  # noqa: BLE001
            pass


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ARG001
    """Python warnings as 'warning: message' lines; those raised inside NOISY packages only at debug."""
    parts = str(filename).replace("\\", "/").split("/")
    noisy = any(p in NOISY for p in parts)
    logger = logging.getLogger("samllm.warnings")
    if noisy:
        logger.debug("%s: %s (%s:%s)", category.__name__, message, filename, lineno)
    else:
        logger.warning("%s", message)


def configure(verbosity: int = 0, stream=None) -> None:
    """Set up the `samllm` logger on stderr for a verbosity (-q -1, -qq -2, default 0, -v 1, -vv 2).

    -q also hides progress bars; -vv lets transformers & co. speak (INFO) and shows their warnings.
    """
    from samllm import progress

    root = logging.getLogger("samllm")
    for h in list(root.handlers):
        if h.get_name() == _HANDLER_NAME:
            root.removeHandler(h)
    handler = _Handler(stream if stream is not None else sys.stderr)
    handler.set_name(_HANDLER_NAME)
    handler.setFormatter(_Format())
    root.addHandler(handler)
    root.setLevel(level_for(verbosity))
    root.propagate = False
    progress.set_quiet(verbosity < 0)
    loud = verbosity >= 2
    quiet_third_party(verbose=loud)
    if loud:
        for name in NOISY:
            logging.getLogger(name).setLevel(logging.INFO)
            if not logging.getLogger(name).handlers:
                logging.getLogger(name).addHandler(handler)
    warnings.showwarning = _show_warning
