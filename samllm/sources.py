"""One opener for every input: `open_recordings(path, **opts)` and `plan(path, **opts)` over the registered
`Source`s (the protocol: samllm.source_api).

Sources register through the entry-point group `samllm.sources` (`name = "module:Object"` in a package's
pyproject). The built-ins are samllm's own entry points (pyproject.toml): converted recordings
(`converters/converted_source.py`), highD (`converters/highd_source.py`), ROS 1/ROS 2 bags
(`converters/rosbag_source.py`) and folders of converted recordings. A third-party input format is one
module and one entry-point line in its own pyproject; every command that reads recordings (convert, info,
dataset, stats, replay) then reads it, on either engine. `register_source(src)` adds one in this process
only (tests, notebooks).

Loading is lazy: the entry points are read, and their modules imported, on the first call that needs the
sources (not at `import samllm`); a source module imports its reader only when it reads. The order in which
sources are asked is their `order` (lowest first; ties by name): converted 10, highD 20, ROS bags 30, a
source that sets none 50, folders of converted recordings 90, so a folder that is a recording, a highD
dataset or a bag is read as that before it is taken as a folder of converted recordings. Sources added with
`register_source` come after the entry points' (or just before the one named `before`).
"""

from __future__ import annotations

import types
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from samllm.errors import SourceError, SourceNotFound
from samllm.recording import Recording
from samllm.source_api import (
    ENTRY_POINT_GROUP,
    OPTIONAL_MEMBERS,
    REQUIRED_MEMBERS,
    Source,
    SourceBase,
    SourceOption,
    SourceTask,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "Opened",
    "Source",
    "SourceOption",
    "SourceTask",
    "detect",
    "get_source",
    "load_recording",
    "load_task",
    "open_recordings",
    "plan",
    "register_source",
    "source_names",
    "unregister_source",
]

#: The package whose entry points are the built-in sources (their absence means stale install metadata).
BUILTIN_MODULES = "samllm.converters."


class Opened:
    """The recordings at a path: `len()` is known before any is read; iterate to read them one by one."""

    def __init__(self, source: str, count: int, recordings: Iterator[Recording]):
        self.source = source
        self._count = count
        self._it = recordings

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[Recording]:
        return self._it


_SOURCES: list[Source] = []
_loaded = False


def _complete(source: Any, where: str) -> Source:
    """`source` with SourceBase's defaults for the members it leaves out.

    Raises:
        SourceError: a required member (name, looks_like, read) is missing.
    """
    missing = [m for m in REQUIRED_MEMBERS if not hasattr(source, m)]
    if missing or not isinstance(getattr(source, "name", None), str) or not source.name:
        raise SourceError(f"{where} is not a samllm source: it needs a name, looks_like and read")
    for member in OPTIONAL_MEMBERS:
        if not hasattr(source, member):
            default = getattr(SourceBase, member)
            bound = types.MethodType(default, source) if callable(default) else default
            setattr(source, member, bound)
    if not source.label:
        source.label = source.name
    return source


def _load_entry_point(ep: Any) -> Source:
    """The Source an entry point names (a Source, or a class called without arguments).

    Raises:
        SourceError: naming the entry point and its package, when it cannot be imported or is no source.
    """
    dist = getattr(getattr(ep, "dist", None), "name", None) or "unknown package"
    where = f"input source plug-in {ep.name!r} ({ep.value}, from {dist}, entry points {ENTRY_POINT_GROUP})"
    try:
        obj = ep.load()
        source = obj() if isinstance(obj, type) else obj
    except Exception as exc:  # anything a third-party module raises on import is that plug-in's fault
        raise SourceError(
            f"{where} cannot be loaded: {type(exc).__name__}: {exc}; fix or uninstall {dist}"
        ) from None
    source = _complete(source, where)
    if source.name != ep.name:
        raise SourceError(f"{where} names itself {source.name!r}; the entry point's name must be its name")
    return source


def _check_loaded(eps: list[Any], found: list[Source]) -> None:
    """Raises SourceError: no built-in source (stale install metadata), an `order` that is no number, or
    two packages declaring one source name."""
    if not any(ep.value.startswith(BUILTIN_MODULES) for ep in eps):
        raise SourceError(
            f"no built-in input source is registered: the installed samllm's metadata has no "
            f"{ENTRY_POINT_GROUP} entry points (it was installed from an older pyproject.toml); "
            "reinstall it: pip install -e . (or make venv)"
        )
    for s, ep in zip(found, eps, strict=True):
        if isinstance(s.order, bool) or not isinstance(s.order, int | float):
            raise SourceError(f"input source plug-in {ep.name!r} ({ep.value}): order must be a number")
    _refuse_shadowed()


def _refuse_shadowed() -> None:
    """Raises SourceError when two installed packages declare a source of one name (importlib.metadata
    would silently take the first on sys.path)."""
    from importlib.metadata import distributions

    owner: dict[str, str] = {}
    for dist in distributions():
        if f"[{ENTRY_POINT_GROUP}]" not in (dist.read_text("entry_points.txt") or ""):
            continue  # most packages: their metadata is not parsed at all
        name = dist.metadata["Name"] or "?"
        for ep in dist.entry_points.select(group=ENTRY_POINT_GROUP):
            if owner.setdefault(ep.name, name) != name:
                raise SourceError(
                    f"two installed packages declare the input source {ep.name!r} ({owner[ep.name]} and "
                    f"{name}, entry points {ENTRY_POINT_GROUP}); uninstall one"
                )


def _ensure_loaded() -> None:
    """Read the entry points once, in `order`; see the module docstring.

    Raises:
        SourceError: a plug-in that cannot be loaded, two of one name, or no built-in source at all.
    """
    global _loaded
    if _loaded:
        return
    _loaded = True
    try:
        from importlib.metadata import entry_points

        eps = list(entry_points(group=ENTRY_POINT_GROUP))
        found = [_load_entry_point(ep) for ep in eps]
        _check_loaded(eps, found)
    except BaseException:
        _loaded = False  # the next call says it again instead of running without sources
        raise
    # A source a plug-in module registered while it was imported stays after the entry points' ones.
    _SOURCES[:] = sorted(found, key=lambda s: (s.order, s.name)) + list(_SOURCES)


def register_source(source: Source, before: str | None = None) -> None:
    """Add `source` in this process; it is asked after the registered ones, or just before the one named
    `before`. Members it leaves out get SourceBase's defaults.

    Raises:
        SourceError: a source of that name is registered already, or `source` is no source.
    """
    _ensure_loaded()
    source = _complete(source, repr(source))
    if any(s.name == source.name for s in _SOURCES):
        raise SourceError(f"a source named {source.name!r} is registered already")
    names = [s.name for s in _SOURCES]
    _SOURCES.insert(names.index(before) if before in names else len(_SOURCES), source)


def unregister_source(name: str) -> None:
    _ensure_loaded()
    _SOURCES[:] = [s for s in _SOURCES if s.name != name]


def sources() -> tuple[Source, ...]:
    """The registered sources, in the order they are asked."""
    _ensure_loaded()
    return tuple(_SOURCES)


def source_names() -> tuple[str, ...]:
    return tuple(s.name for s in sources())


def get_source(name: str) -> Source:
    """The source registered as `name`.

    Raises:
        SourceError: none of that name in this process (a Ray worker knows the entry points' sources,
            not those added with register_source in the driver).
    """
    for s in sources():
        if s.name == name:
            return s
    raise SourceError(
        f"no input source named {name!r} in this process (registered: {', '.join(source_names())}); "
        f"a source added with register_source is known to its own process only: for --engine ray, "
        f"register it through the {ENTRY_POINT_GROUP} entry points"
    )


def _claims(source: Source, path: Path) -> bool:
    try:
        return bool(source.looks_like(path))
    except Exception as exc:  # looks_like must answer False for what it cannot read; say whose it is
        raise SourceError(
            f"input source {source.name!r} failed while recognising it: {type(exc).__name__}: {exc}", path
        ) from None


def source_for(path: Path) -> Source:
    """The source that reads `path` (the first, in order, whose `looks_like` answers True).

    Raises:
        SourceNotFound: nothing at `path`.
        SourceError: no source recognises it (an unreadable MCAP says what is wrong with it).
    """
    path = Path(path)
    for s in sources():
        if _claims(s, path):
            return s
    if not path.exists():
        raise SourceNotFound("no such file or folder", path)
    if path.is_file() and path.suffix == ".mcap":
        from samllm.converters.detect import mcap_problem

        raise SourceError(f"not a readable MCAP file ({mcap_problem(path)})", path)
    raise SourceError(
        "not a recognised source: expected " + "; ".join(s.label for s in sources()),
        path,
    )


def detect(path: Path) -> str:
    """The name of the source that reads `path` (see `source_for`)."""
    return source_for(path).name


def _inputs(path: Path | Sequence[Path]) -> tuple[Source, Any]:
    """(source, what it reads) for one input, or for several read as one recording (`many_inputs`).

    Raises:
        SourceError: several inputs that are not all of one source that reads split inputs.
    """
    if isinstance(path, str | Path):
        return source_for(Path(path)), Path(path)
    parts = [Path(p) for p in path]
    if not parts:
        raise SourceError("no input given")
    first = source_for(parts[0])
    if len(parts) == 1:
        return first, parts[0]
    if not first.many_inputs:
        splits = [s.label for s in sources() if s.many_inputs] or ["none"]
        raise SourceError(
            f"several inputs are read as one recording only by sources of split inputs ({'; '.join(splits)});"
            f" this is one of the {first.label}: convert such inputs one at a time",
            parts[0],
        )
    for p in parts[1:]:
        if source_for(p) is not first:
            raise SourceError(
                f"several inputs are read as one recording only when all are {first.label} (split inputs); "
                "convert other inputs one at a time",
                p,
            )
    return first, parts


def plan(path: Path | Sequence[Path], recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
    """The work for `path` (or several inputs read as one): picklable SourceTasks, one per recording where
    the source can tell them apart, in a fixed order; `load_task` reads each (in any process).

    Raises:
        SourceError: see `source_for`, and what the source finds wrong while planning.
    """
    src, what = _inputs(path)
    return list(src.plan(what, recordings, **opts))


def load_task(task: SourceTask) -> Iterator[Recording]:
    """The recording(s) of one task, read by the source that planned it."""
    return get_source(task.source).load(task)


def check_input(path: Path) -> Any:
    """The raw input's own check by its source (errors and warnings per recording), or None where the source
    has none (samllm.validate then checks each recording read from it)."""
    return source_for(Path(path)).check(Path(path))


def open_recordings(path: Path | Sequence[Path], recordings: set[int] | None = None, **opts: Any) -> Opened:
    """The recordings at `path` (any registered source), or several inputs read as one (split ROS bags).

    Args:
        path: an input, or a sequence of parts of one (a source with `many_inputs`).
        recordings: the recording numbers to keep, where the source selects recordings (highD).
        opts: the source's options (ROS bags: topic, exclude_topics, lanes, time_source, rate, ...).

    Raises:
        SourceError: see `source_for`, and whatever the source finds wrong.
    """
    src, what = _inputs(path)
    return Opened(src.name, src.count(what, recordings, **opts), src.read(what, recordings, **opts))


def load_recording(path: Path, **opts: Any) -> Recording:
    """The one recording at `path`.

    Raises:
        SourceError: no recording there, or several (name one of them).
    """
    opened = open_recordings(path, **opts)
    if len(opened) != 1:
        raise SourceError(
            f"holds {len(opened)} recordings; name one of them (replay and load read one at a time, "
            "e.g. data/01 for a highD recording)",
            path,
        )
    return next(iter(opened))


# --- options: what commands offer, pass and validate without naming a source ----------------------------


def all_options() -> list[tuple[SourceOption, tuple[str, ...]]]:
    """Every option the registered sources declare, once per key, in source order, with the names of the
    sources that take it.

    Raises:
        SourceError: two sources declare one key with different flags or types, or one flag for two keys.
    """
    by_key: dict[str, tuple[SourceOption, list[str]]] = {}
    flags: dict[str, str] = {}
    for s in sources():
        for opt in s.options:
            if flags.setdefault(opt.flag, opt.key) != opt.key:
                raise SourceError(
                    f"input source {s.name!r} declares {opt.flag} for {opt.key!r}; it is {flags[opt.flag]!r}"
                    " of another source"
                )
            first, names = by_key.setdefault(opt.key, (opt, []))
            if (first.flag, first.type, first.multiple) != (opt.flag, opt.type, opt.multiple):
                raise SourceError(
                    f"input source {s.name!r} declares option {opt.key!r} unlike {names[0]!r} does "
                    f"({opt.flag} {opt.type} against {first.flag} {first.type})"
                )
            names.append(s.name)
    return [(opt, tuple(names)) for opt, names in by_key.values()]


def source_options(
    path: Path | Sequence[Path], values: dict[str, Any], given: set[str] | frozenset[str] = frozenset()
) -> dict[str, Any]:
    """The keyword options for the source of `path`, from command-line `values` (by key): each option it
    declares, through its `parse`; a value left at None (or an empty list) is left out.

    Raises:
        SourceError: an option in `given` (set on the command line) that this input's source does not take.
    """
    src, _ = _inputs(path)
    own = {opt.key: opt for opt in src.options}
    for key in sorted(given - set(own)):
        takers = [s.name for s in sources() for o in s.options if o.key == key]
        flag = next((o.flag for s in sources() for o in s.options if o.key == key), key)
        raise SourceError(
            f"{flag} is not an option of {src.label} (it is for: {', '.join(takers) or 'no source'})",
            path if isinstance(path, str | Path) else next(iter(path)),
        )
    out = {}
    for key, opt in own.items():
        value = opt.value(values.get(key, opt.default))
        if value is not None:
            out[key] = value
    return out
