"""A third-party input source as a package ships one: this module plus one entry-point line
(`toy = tests.toy_source_plugin:ToySource` in the `samllm.sources` group; tests/test_source_plugins.py
writes the dist-info that holds it onto sys.path). It uses only samllm.source_api and the converters'
shared assembly, and none of samllm's commands or engines knows it.

Format: a folder `NAME.toys/` of `*.csv` files, one recording each: a first line `# toy`, then
`t,id,x,y,vx,vy` rows (s, m, m/s) at 10 Hz on a straight three-lane road along +x (markings at y = 0,
-3.5, -7, -10.5 m). The option --toy-prefix is put before each recording id (the file's stem).
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from samllm.converters.build import Agents, States, build_recording, straight_road
from samllm.errors import SourceError
from samllm.recording import Recording
from samllm.source_api import SourceOption, SourceTask

MARKINGS = (0.0, -3.5, -7.0, -10.5)
RATE = 10.0


def _files(path: Path) -> list[Path]:
    if not (path.is_dir() and path.suffix == ".toys"):
        return []
    return sorted(p for p in path.glob("*.csv") if p.is_file())


def read_toy(path: Path, prefix: str = "") -> Recording:
    """One toy file as a validated Recording (id: prefix + the file's stem)."""
    with open(path, encoding="utf-8") as fh:
        if fh.readline().strip() != "# toy":
            raise SourceError("not a toy file (first line must be '# toy')", path, line=1)
        rows = list(csv.DictReader(fh))
    if not rows:
        raise SourceError("no rows", path, line=2)
    col = {k: np.array([float(r[k]) for r in rows]) for k in ("t", "id", "x", "y", "vx", "vy")}
    n = len(rows)
    frame = np.round(col["t"] * RATE).astype(np.int64)
    ids = col["id"].astype(np.int64)
    zeros, ones = np.zeros(n), np.ones(n)
    states = States(
        frame, ids, col["x"], col["y"], col["vx"], col["vy"], zeros, zeros, zeros, 4.5 * ones, 1.8 * ones,
        np.full(n, 2),
    )  # fmt: skip
    uid = np.unique(ids)
    agents = Agents(
        uid,
        ["car"] * len(uid),
        np.full(len(uid), 4.5),
        np.full(len(uid), 1.8),
        np.full(len(uid), 2),
        np.array([frame[ids == a].min() for a in uid]),
        np.array([frame[ids == a].max() for a in uid]),
    )
    rid = prefix + path.stem
    return build_recording(
        rid,
        states,
        agents,
        straight_road(rid, [(2, 1, MARKINGS)], (-100.0, 2000.0)),
        source="toy",
        source_path=str(path),
        frame_rate=RATE,
        first_frame=0,
        lanes_inferred=False,
        where=str(path),
    )


class ToySource:
    """Toy drives; it plans one task per file, so the engines spread a folder over their workers."""

    name = "toy"
    label = "toy drives (a folder NAME.toys of '# toy' CSV files)"
    order = 50
    options = (SourceOption("toy_prefix", "--toy-prefix", "Toy drives: text put before each recording id."),)
    many_inputs = False

    def looks_like(self, path: Path) -> bool:
        return bool(_files(path))

    def count(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> int:
        return len(_files(path))

    def plan(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> list[SourceTask]:
        prefix = opts.get("toy_prefix", "")
        return [SourceTask(self.name, prefix + f.stem, f, dict(opts)) for f in _files(path)]

    def load(self, task: SourceTask) -> Iterator[Recording]:
        yield read_toy(task.input, task.options.get("toy_prefix", ""))

    def read(self, path: Path, recordings: set[int] | None = None, **opts: Any) -> Iterator[Recording]:
        for f in _files(path):
            yield read_toy(f, opts.get("toy_prefix", ""))

    def check(self, path: Path) -> Any:
        return None


def write_toy(path: Path, seed: int) -> Path:
    """A toy file: 12 s of three cars at 10 Hz; car 2 changes to the left lane between 4 and 7 s."""
    rng = np.random.default_rng(seed)
    v = 25 + rng.uniform(0, 5, 3)
    lines = ["# toy", "t,id,x,y,vx,vy"]
    for k in range(121):
        t = k / RATE
        s = np.clip((t - 4.0) / 3.0, 0.0, 1.0)
        y2 = -8.75 + 3.5 * (3 * s**2 - 2 * s**3)
        vy2 = 3.5 * (6 * s - 6 * s**2) / 3.0 if 0 < s < 1 else 0.0
        lines += [
            f"{t:.1f},1,{10 + v[0] * t:.3f},-5.25,{v[0]:.3f},0",
            f"{t:.1f},2,{60 + v[1] * t:.3f},{y2:.4f},{v[1]:.3f},{vy2:.4f}",
            f"{t:.1f},3,{110 + v[2] * t:.3f},-1.75,{v[2]:.3f},0",
        ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
