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
            "highD dataset folders: recordings to convert, e.g. 1-10,12.",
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

    def check(self, task: SourceTask) -> list[str]:
        """What only the raw files show (`samllm info --check`, samllm.validate.inspect_highd): tracksMeta's
        numLaneChanges against the laneId changes of the tracks (the converter recomputes the count, so the
        converted recording cannot tell)."""
        import pyarrow as pa

        from samllm.converters.csv_table import read_typed_csv
        from samllm.lanes import count_lane_changes

        files = task.input
        tmeta = read_typed_csv(
            files.tracks_meta, {"id": pa.int64(), "numLaneChanges": pa.int64()}, optional=set()
        )
        raw = read_typed_csv(
            files.tracks, {"frame": pa.int64(), "id": pa.int64(), "laneId": pa.int64()}, optional=set()
        )
        changes = count_lane_changes(
            raw.column("id").to_numpy(), raw.column("frame").to_numpy(), raw.column("laneId").to_numpy()
        )
        ids, stated = tmeta.column("id").to_numpy(), tmeta.column("numLaneChanges").to_numpy()
        bad = [(int(i), int(n), changes.get(int(i), 0)) for i, n in zip(ids, stated, strict=True)]
        bad = [b for b in bad if b[1] != b[2]]
        if not bad:
            return []
        return [
            f"{files.tracks_meta.name}: numLaneChanges disagrees with laneId changes for {len(bad)} "
            "vehicle(s): " + ", ".join(f"id {i}: {n} vs {c}" for i, n, c in bad[:3])
        ]
