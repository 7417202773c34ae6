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
    if root == Path(root.anchor):
        raise SamllmError(
            f"output folder {outdir} is the filesystem root; choose an output folder of its own"
        )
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
    """Refuse an output path that is, contains or lies inside an input (writing it would destroy the input),
    or that exists and is neither a regular file nor a folder (a device such as /dev/null, a FIFO, a socket:
    the atomic rename would replace it with a file).

    Raises:
        SamllmError: naming both paths.
    """
    refuse_special(output)
    out = Path(output).resolve()
    for inp in inputs:
        src = Path(inp).resolve()
        same = out == src or _same_file(out, src)
        if same or src.is_relative_to(out) or (src.is_dir() and out.is_relative_to(src)):
            raise SamllmError(
                f"output {output} would overwrite or lie inside the input {inp}; choose another output folder"
            )


def _same_file(a: Path, b: Path) -> bool:
    """Two existing paths that are one file (a hard link, a bind mount)."""
    try:
        return a.exists() and b.exists() and a.samefile(b)
    except OSError:
        return False


def refuse_special(output: Path) -> None:
    """Refuse an existing output that is not a regular file or a folder (device, FIFO, socket).

    Raises:
        SamllmError: naming the path and what it is.
    """
    import stat

    try:
        mode = Path(output).stat().st_mode
    except OSError:
        return  # nothing there (or unreadable: the write itself will say)
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return
    kind = (
        "a character device"
        if stat.S_ISCHR(mode)
        else "a block device"
        if stat.S_ISBLK(mode)
        else "a FIFO"
        if stat.S_ISFIFO(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "not a regular file"
    )
    raise SamllmError(f"output {output} is {kind}; samllm writes only regular files: choose another output")


def refuse_foreign_tree(folder: Path, ours: set[str]) -> None:
    """Refuse to replace `folder` when anything inside it, at any depth, is not one of `ours` (paths relative
    to the folder, in posix form: files and the folders that hold them).

    Raises:
        SamllmError: naming up to five foreign paths.
    """
    folder = Path(folder)
    if not folder.is_dir():
        refuse_foreign(folder, ())
        return
    foreign = sorted(
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if p.relative_to(folder).as_posix() not in ours
    )
    if foreign:
        raise SamllmError(
            f"{folder} exists and holds files samllm did not write ({', '.join(foreign[:5])}); "
            "it is not replaced: move them or choose another output folder"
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
