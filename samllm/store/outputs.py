"""A converted recording's outputs (Parquet folder and MCAP file) written as one result."""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path

from samllm.errors import SamllmError
from samllm.recording import Recording
from samllm.store.atomic import atomic_dir, atomic_file, signals_deferred
from samllm.store.mcap_writer import write_mcap_file
from samllm.store.parquet import META_FILE, OUR_FILES, looks_like_parquet_recording, write_parquet_files
from samllm.store.paths import refuse_foreign


def _samllm_mcap(path: Path) -> bool:
    """An MCAP file with a samllm.recording metadata record (a converted recording or a replay)."""
    from samllm.store.channels import RECORDING_METADATA
    from samllm.store.mcap_reader import open_reader

    try:
        with open(path, "rb") as fh:
            return any(m.name == RECORDING_METADATA for m in open_reader(fh).iter_metadata())
    except Exception:  # not an MCAP at all, or damaged: not ours to replace either
        return False


def save_recording(rec: Recording, folder: Path | None, mcap: Path | None, scene: bool = True) -> list[Path]:
    """Write `rec` as the Parquet folder `folder` and/or the MCAP file `mcap`, together.

    Both are written under temporary names first and renamed only when both are complete, so a failure or
    an interrupt while writing either leaves the previous pair (or nothing), never a new folder beside an old
    or missing MCAP. The renames at the end run with SIGINT/SIGTERM held, so an interrupt cannot fall
    between them (it is delivered right after).

    Returns:
        the paths written, folder first.

    Raises:
        SamllmError: `folder` holds files samllm did not write, or `mcap` is a folder.
    """
    if folder is not None:
        refuse_foreign(Path(folder), OUR_FILES)
        if Path(folder).is_dir() and any(Path(folder).iterdir()) and not looks_like_parquet_recording(folder):
            raise SamllmError(
                f"{folder} exists and is not a recording samllm wrote (no {META_FILE}); it is not replaced: "
                "move it or choose another output folder"
            )
    if mcap is not None and Path(mcap).is_dir():
        raise SamllmError(f"{mcap} is a folder; an MCAP file cannot replace it")
    if mcap is not None and Path(mcap).is_file() and not _samllm_mcap(Path(mcap)):
        raise SamllmError(
            f"{mcap} exists and is not an MCAP samllm wrote (no samllm.recording metadata); it is not "
            "replaced: move it or choose another output folder"
        )
    written: list[Path] = []
    # The MCAP context is entered last, so it is committed first and the folder (the larger rename) second;
    # if the MCAP fails, neither context commits.
    with ExitStack() as stack:
        if folder is not None:
            write_parquet_files(rec, stack.enter_context(atomic_dir(Path(folder))))
            written.append(Path(folder))
        tmp_mcap = stack.enter_context(atomic_file(Path(mcap))) if mcap is not None else None
        if mcap is not None and tmp_mcap is not None:
            write_mcap_file(rec, tmp_mcap, scene=scene)
            written.append(Path(mcap))
        with signals_deferred():  # both renames, or (interrupted before this point) neither
            stack.close()
    return written
