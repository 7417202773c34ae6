"""A 2-node Ray cluster on loopback (ray.cluster_utils.Cluster) loses its worker node mid-run: the tasks
it held are rerun on the head and the outputs are exactly the local engine's."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")

from samllm.engine import Task, get_engine  # noqa: E402
from samllm.engine.jobs import convert_one, source_tasks  # noqa: E402
from samllm.synthetic import write_synthetic_highd  # noqa: E402
from tests.engine_helpers import slow, tree_bytes  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_node_removed_mid_run_still_finishes_with_local_output(tmp_path, monkeypatch):
    from ray.cluster_utils import Cluster

    raw = tmp_path / "raw"
    for rid in range(1, 7):
        write_synthetic_highd(raw, recording_id=rid, num_vehicles=6, num_frames=300, seed=rid)

    def tasks(outdir):
        return [Task(t.name, (*t.args, outdir, "mcap", True, [raw])) for t in source_tasks(raw)]

    with get_engine("local") as engine:
        engine.map(convert_one, tasks(tmp_path / "loc"))

    if ray.is_initialized():
        ray.shutdown()
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    )
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        worker = cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        removed: list[bool] = []

        def on_result(outcome) -> None:
            if not removed:  # the first recording is back: take the worker node away with work on it
                cluster.remove_node(worker)
                removed.append(True)

        with get_engine("ray", address=cluster.address, workers=2) as engine:
            assert engine.cluster_cpus() == 2.0
            out = engine.map(
                slow,
                [Task(t.name, (1.5, convert_one, *t.args)) for t in tasks(tmp_path / "ray")],
                on_result=on_result,
            )
            alive = [n for n in ray.nodes() if n["Alive"]]
        assert removed and len(alive) == 1
        assert [o.name for o in out] == ["01", "02", "03", "04", "05", "06"]
        assert all(o.ok for o in out), [o.error for o in out]
        assert tree_bytes(tmp_path / "ray") == tree_bytes(tmp_path / "loc")
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()
