"""Output paths that stay inside their output folder and never land on an input."""

from __future__ import annotations

from pathlib import Path

from samllm import schema
from samllm.errors import SamllmError


def child(outdir: Path, name: str) -> Path:
    """OUTDIR/name for a name made from file contents (a recording id), checked to stay inside OUTDIR.

    Raises:
        SamllmError: an unsafe name (see schema.check_recording_id) or a path that resolves elsewhere.
    """
    schema.check_recording_id(name.removesuffix(".mcap"))
    root = Path(outdir).resolve()
    path = (root / name).resolve()
    if path.parent != root:
        raise SamllmError(f"output {name!r} would be written outside {outdir}")
    return Path(outdir) / name


def input_paths(path: Path) -> list[Path]:
    """The files or folders an input argument stands for: itself, or for a highD prefix (data/01) its
    files."""
    path = Path(path)
    if path.exists():
        return [path]
    return sorted(path.parent.glob(f"{path.name}_*")) if path.parent.is_dir() else []


def refuse_overlap(output: Path, inputs: list[Path]) -> None:
    """Refuse an output path that is, contains or lies inside an input (writing it would destroy the input).

    Raises:
        SamllmError: naming both paths.
    """
    out = Path(output).resolve()
    for inp in inputs:
        src = Path(inp).resolve()
        if out == src or src.is_relative_to(out) or (src.is_dir() and out.is_relative_to(src)):
            raise SamllmError(
                f"output {output} would overwrite or lie inside the input {inp}; choose another output folder"
            )


def refuse_foreign(folder: Path, ours: set[str] | frozenset[str] | tuple[str, ...]) -> None:
    """Refuse to replace `folder` as a whole when it holds entries samllm did not write (names outside `ours`)
    or is not a folder: replacing it would delete a user's files.

    Raises:
        SamllmError: naming the folder and up to five foreign entries.
    """
    folder = Path(folder)
    if folder.is_dir():
        foreign = sorted(p.name for p in folder.iterdir() if p.name not in ours)
        if foreign:
            raise SamllmError(
                f"{folder} exists and holds files samllm did not write ({', '.join(foreign[:5])}); "
                "it is not replaced: move them or choose another output folder"
            )
    elif folder.exists():
        raise SamllmError(f"{folder} exists and is not a folder; it is not replaced")
