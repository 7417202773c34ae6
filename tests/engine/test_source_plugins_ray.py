"""A source installed through the `samllm.sources` entry-point group works on the Ray engine as on the local
one: the driver plans the toy source's tasks, each Ray worker finds the plug-in through the same entry
points (its own registry, never the driver's objects) and reads its task; convert, dataset and replay
give the local engine's outputs byte for byte (tests/test_source_plugins.py has the local side)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")

from samllm import sources  # noqa: E402
from samllm.cli.main import main  # noqa: E402
from tests.engine_helpers import mcap_content, tree_bytes  # noqa: E402
from tests.test_source_plugins import TOY_ENTRY_POINT, install  # noqa: E402
from tests.toy_source_plugin import write_toy  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module", autouse=True)
def toy_on_ray(tmp_path_factory):
    """The toy plug-in installed for this process and for a private Ray's workers (PYTHONPATH)."""
    site = install(tmp_path_factory.mktemp("site"), "toy-samllm", TOY_ENTRY_POINT)
    if ray.is_initialized():
        ray.shutdown()
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(site))
        mp.setattr(sources, "_SOURCES", [])
        mp.setattr(sources, "_loaded", False)
        mp.setenv(
            "PYTHONPATH",
            os.pathsep.join(p for p in (str(site), str(ROOT), os.environ.get("PYTHONPATH")) if p),
        )
        mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
        ray.init(
            address="local",
            num_cpus=2,
            include_dashboard=False,
            log_to_driver=False,
            _node_ip_address="127.0.0.1",
        )
        yield
        ray.shutdown()


def run(*args) -> int:
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    return int(exc.value.code or 0)


@pytest.mark.slow  # a private Ray, then tasks and actors: ~40 s on 2 shared cores
def test_toy_plugin_convert_dataset_replay_on_ray_equal_local(tmp_path, capsys):
    toys = tmp_path / "drive.toys"
    for i, name in enumerate("abc"):
        write_toy(toys / f"{name}.csv", seed=i)
    ray_opts = ("--engine", "ray", "--workers", "2")
    assert run("-q", "convert", toys, tmp_path / "cl", "--toy-prefix", "r") == 0
    assert run("-q", "convert", toys, tmp_path / "cr", "--toy-prefix", "r", *ray_opts) == 0
    loc = tree_bytes(tmp_path / "cl")
    assert len(loc) == 3 * 5 and "ra.mcap" in loc and tree_bytes(tmp_path / "cr") == loc

    assert run("-q", "dataset", toys, tmp_path / "dl", "--seed", "3") == 0
    assert run("-q", "dataset", toys, tmp_path / "dr", "--seed", "3", *ray_opts) == 0
    dl = tree_bytes(tmp_path / "dl")
    assert json.loads(dl["stats.json"])["by_intention"]["left"] == 3 and tree_bytes(tmp_path / "dr") == dl

    docs = []
    for out, opts in ((tmp_path / "rl", ()), (tmp_path / "rr", ray_opts)):
        capsys.readouterr()
        assert run("-q", "replay", toys, out, "--predictor", "cv", "--json", *opts) == 0
        docs.append(json.loads(capsys.readouterr().out))
    counts = [[r["predictions"] for r in d["recordings"]] for d in docs]
    assert counts[0] == counts[1] and len(counts[0]) == 3 and min(counts[0]) > 0
    for name in ("a.mcap", "b.mcap", "c.mcap"):
        got = mcap_content(tmp_path / "rr" / name)
        assert any(t == "/samllm/prediction" for t, *_ in got["messages"])
        assert got == mcap_content(tmp_path / "rl" / name)
