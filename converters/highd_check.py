"""The raw highD files' own check (`samllm info --check` on highD, `check_highd`): the converter's checks
(a file it rejects is one error), tracksMeta's numLaneChanges against the laneId changes (the converter
recomputes the count, so only the raw files show a wrong one), then the recording checks of samllm.validate
on the converted recording."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from samllm.converters.csv_table import read_typed_csv
from samllm.converters.highd import find_recordings, read_recording
from samllm.errors import SamllmError
from samllm.lanes import count_lane_changes
from samllm.validate import CheckResult, inspect_recording


def check_highd(path: Path) -> list[str]:
    """Errors of raw highD recording(s) at `path` (see inspect_highd)."""
    return inspect_highd(path).errors


def inspect_highd(path: Path) -> CheckResult:
    """Errors and warnings of raw highD recording(s) at `path` (folder, prefix or file): the converter's own
    checks (a rejected file is one error), tracksMeta numLaneChanges against laneId changes, then
    `inspect_recording` on the converted recording. Messages start with the recording id."""
    problems: list[str] = []
    warnings: list[str] = []
    for files in find_recordings(Path(path)):
        rid = files.recording_id
        try:
            rec = read_recording(files)
        except SamllmError as exc:
            problems.append(f"{rid}: {exc}")
            continue
        tmeta = read_typed_csv(
            files.tracks_meta, {"id": pa.int64(), "numLaneChanges": pa.int64()}, optional=set()
        )
        raw = read_typed_csv(
            files.tracks, {"frame": pa.int64(), "id": pa.int64(), "laneId": pa.int64()}, optional=set()
        )
        changes = count_lane_changes(
            raw.column("id").to_numpy(), raw.column("frame").to_numpy(), raw.column("laneId").to_numpy()
        )
        bad = [
            (int(i), int(n), changes.get(int(i), 0))
            for i, n in zip(
                tmeta.column("id").to_numpy(), tmeta.column("numLaneChanges").to_numpy(), strict=True
            )
            if changes.get(int(i), 0) != n
        ]
        if bad:
            problems.append(
                f"{rid}: {files.tracks_meta.name}: numLaneChanges disagrees with laneId changes for "
                f"{len(bad)} vehicle(s): " + ", ".join(f"id {i}: {n} vs {c}" for i, n, c in bad[:3])
            )
        res = inspect_recording(rec)
        problems += [f"{rid}: {p}" for p in res.errors]
        warnings += [f"{rid}: {p}" for p in res.warnings]
    return CheckResult(problems, warnings)
