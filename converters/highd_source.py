"""highD (and the simulator's highD-layout output) as a source: a dataset folder, a recording prefix
(`data/01`) or one of its files; one task per recording, so the engines convert, sample or check a dataset
folder recording by recording."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from samllm.source_api import SourceBase, SourceOption, SourceTask

if TYPE_CHECKING:
    from samllm.recording import Recording


def _recording_list(text: str) -> set[int] | None:
    from samllm.converters.detect import parse_recording_list

    return parse_recording_list(text)


class HighDSource(SourceBase):
    name = "highD"
    label = "highD recordings (a dataset folder, a prefix such as data/01, or 01_tracks.csv)"
    order = 20
    options = (
        SourceOption(
            "recordings",
            "--recordings",
            "highD dataset folders: the recordings to read, e.g. 1-10,12.",
            parse=_recording_list,
        ),
    )

    def looks_like(self, path: Path) -> bool:
        from samllm.converters import highd
        from samllm.converters.detect import highd_prefix_exists

        path = Path(path)
        return (path.exists() or highd_prefix_exists(path)) and highd.looks_like_highd(path)

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        from samllm.converters import highd

        return len(highd.find_recordings(path, recordings))

    def plan(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        from samllm.converters import highd

        return [SourceTask(self.name, f.recording_id, f) for f in highd.find_recordings(path, recordings)]

    def load(self, task: SourceTask) -> Iterator[Recording]:
        from samllm.converters import highd

        yield highd.read_recording(task.input)

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        from samllm.converters import highd

        for files in highd.find_recordings(path, recordings):
            yield highd.read_recording(files)

    def check(self, path: Path) -> Any:
        """The raw files' own check (samllm.converters.highd_check.inspect_highd): also tracksMeta's
        numLaneChanges against the laneId changes, which the converter recomputes and so only the raw
        files show; a recording the converter rejects is one error, the others are still checked."""
        from samllm.converters.highd_check import inspect_highd

        return inspect_highd(path)
