"""What an input source is: the `Source` protocol, the options it declares and the tasks it plans.

This module is the contract between `samllm.sources` (the registry and the opener every command uses) and
the source modules in `converters/` (and third-party packages): it imports nothing of samllm but the
errors and, for type checks, the Recording, so a source module can import it from the bottom layer.

A source recognises its inputs by content (`looks_like`), says how many recordings an input holds
(`count`), reads them one at a time (`read`), and plans the work (`plan`): picklable `SourceTask`s, one per
unit of work (a recording where the format allows it), that an engine ships to its workers, where the same
source turns each back into Recordings (`load`). It declares the options it takes (`options`), so commands
offer, pass and validate them without knowing which source they belong to, and whether several inputs
read together make one recording (`many_inputs`, as split ROS bags).

`SourceBase` gives every member but `name`, `looks_like` and `read` a default (one task per input, no
options, asked in the middle of the built-ins), so a minimal source is three members.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from samllm.recording import Recording

#: The entry-point group sources register through: `name = "module:Object"` in a package's pyproject
#: (`[project.entry-points."samllm.sources"]`); the object is a Source, or a class called without arguments.
ENTRY_POINT_GROUP = "samllm.sources"

#: Where a source without its own `order` is asked: after converted recordings (10), highD (20) and ROS bags
#: (30), before folders of converted recordings (90, the catch-all of folders).
DEFAULT_ORDER = 50

OPTION_TYPES = ("text", "int", "float", "path", "file", "choice", "flag")


@dataclass(frozen=True)
class SourceOption:
    """One option a source takes: offered by the commands that read inputs (`samllm convert --<flag>`),
    validated there (type, range, choices), and passed to the source as `key=value`.

    Attributes:
        key: the keyword `plan`/`count`/`read` receive (e.g. "exclude_topics").
        flag: the command-line spelling (e.g. "--exclude-topic").
        help: one sentence for --help, saying which inputs it is for ("ROS bags: ...").
        type: "text", "int", "float" (finite), "path", "file" (a path that is no folder), "choice" (one
            of `choices`) or "flag" (on/off).
        default: the value when not given (shown in --help when `show_default`); None or an empty list
            means "not given": the key is left out and the source's own default applies.
        multiple: repeatable; the source gets a tuple.
        minimum, maximum, min_open: the allowed range of "int"/"float" values.
        parse: turns the command-line value into the keyword's value (e.g. "1-10,12" -> {1..10, 12});
            it raises samllm.errors.SamllmError for a bad value.
        metavar, show_default: how --help shows it.
    """

    key: str
    flag: str
    help: str
    type: str = "text"
    default: Any = None
    multiple: bool = False
    choices: tuple[str, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    min_open: bool = False
    parse: Callable[[Any], Any] | None = None
    metavar: str | None = None
    show_default: bool = False

    def value(self, raw: Any) -> Any:
        """The keyword's value for the command-line value `raw` (None: leave the key out)."""
        if raw is None or (self.multiple and not raw):
            return None
        if self.multiple:
            raw = tuple(raw)
        return self.parse(raw) if self.parse is not None else raw


@dataclass(frozen=True)
class SourceTask:
    """One unit of work a source planned: picklable (plain values, Paths and the source's own dataclasses),
    so an engine can send it to another process, where `samllm.sources.load_task` asks the source named
    `source` to read it.

    Attributes:
        source: the registered name of the source that planned it (and reads it).
        name: how the task is reported (the recording id, or the input's file name).
        input: what the source reads: a Path, a list of Paths (several inputs read as one), or a
            description of the source's own (highD: the recording's three files).
        options: the source's keyword options, as the command passed them.
        recordings: the recording numbers to keep, where the source selects recordings (highD).
    """

    source: str
    name: str
    input: Any
    options: dict[str, Any] = field(default_factory=dict)
    recordings: frozenset[int] | None = None


@runtime_checkable
class Source(Protocol):
    """An input format (see the module docstring); `SourceBase` supplies the defaults."""

    #: The registered name (the entry point's name): how tasks name their source.
    name: str
    #: What its inputs are called in messages, plural ("ROS bags (a ROS 1 .bag, ...)").
    label: str
    #: When it is asked, lowest first (ties: by name); see DEFAULT_ORDER.
    order: int
    #: The options it takes (SourceOption), in --help order.
    options: tuple[SourceOption, ...]
    #: Whether several inputs read together are one recording (split bags): `plan`, `count` and `read`
    #: then get a list of paths.
    many_inputs: bool

    def looks_like(self, path: Path) -> bool:
        """Whether `path` is this source's input (by content and layout, not by name alone). Never raises;
        `path` may not exist (a highD prefix names files that start with it)."""
        ...

    def count(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> int:
        """How many recordings `read` yields (cheaply where the format allows). `path` is a Path (a list of
        Paths for a source with `many_inputs`)."""
        ...

    def read(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        """The recordings at `path`, validated, one at a time.

        Raises:
            SourceError: naming the file, line or field that is wrong.
        """
        ...

    def plan(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        """The work for `path`, in a fixed order: one SourceTask per recording where the format can tell
        them apart without reading them, else one for the input.

        Raises:
            SourceError: nothing readable at `path`, a requested recording missing.
        """
        ...

    def load(self, task: SourceTask) -> Iterator[Recording]:
        """The recordings of one task `plan` made (in a worker: no state from `plan` is at hand)."""
        ...

    def check(self, path: Path) -> Any:
        """The raw input's own check for `samllm info --check`, or None to let samllm.validate check each
        recording read from it: an object with `errors` and `warnings` (lists of text, each starting with
        "<recording_id>: "), which sees what only the raw files show (highD: tracksMeta's lane-change
        counts) and goes on past a recording that cannot be read."""
        ...


def input_name(path: Path | Sequence[Path]) -> str:
    """How a one-task input is reported: its file or folder name (the first one's for several)."""
    first = Path(path) if isinstance(path, str | Path) else Path(next(iter(path)))
    return first.name


class SourceBase:
    """Defaults for a Source: no options, one input at a time, asked at DEFAULT_ORDER, one task per input
    (`count` is the number of tasks, so a source whose inputs hold several recordings overrides it)."""

    name: str = ""
    label: str = ""
    order: int = DEFAULT_ORDER
    options: tuple[SourceOption, ...] = ()
    many_inputs: bool = False

    def read(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        raise NotImplementedError

    def count(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> int:
        return len(self.plan(path, recordings, **opts))

    def plan(self, path: Any, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        keep = None if recordings is None else frozenset(recordings)
        return [SourceTask(self.name, input_name(path), path, dict(opts), keep)]

    def load(self, task: SourceTask) -> Iterator[Recording]:
        wanted = None if task.recordings is None else set(task.recordings)
        return self.read(task.input, wanted, **task.options)

    def check(self, path: Path) -> Any:
        return None


#: The members a source may leave out, with their defaults (SourceBase's).
OPTIONAL_MEMBERS = ("label", "order", "options", "many_inputs", "count", "plan", "load", "check")
REQUIRED_MEMBERS = ("name", "looks_like", "read")
