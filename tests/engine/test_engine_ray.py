"""--engine ray gives exactly the local engine's outputs (convert, dataset, replay with cv and the tiny
LLM), also when a worker is killed mid-run; a failed recording is named and the others finish.

One private local Ray (address="local", 2 CPUs) serves the whole module: starting one takes seconds.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]')")

from samllm.cli.main import main  # noqa: E402
from samllm.engine import Setup, Task, get_engine  # noqa: E402
from samllm.synthetic import write_synthetic_highd  # noqa: E402
from tests.engine_helpers import kill_once, kill_once_stateful, mcap_content, tree_bytes  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY_LLM = {
    "adapter": "none",
    "model": "tiny-random-llama",
    "format": "sam",
    "dtype": "float32",
    "max_new_tokens": 8,
    "retries": 0,
}


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """A private Ray for this module; its workers can import `tests.` (the fault-injection helpers)."""
    if ray.is_initialized():
        ray.shutdown()
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), old) if p)
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        _node_ip_address="127.0.0.1",
    )
    yield
    ray.shutdown()
    if old is None:
        os.environ.pop("PYTHONPATH", None)
    else:
        os.environ["PYTHONPATH"] = old


@pytest.fixture(scope="module")
def raw3(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw3")
    for rid in (1, 2, 3):
        write_synthetic_highd(root, recording_id=rid, num_vehicles=14, num_frames=700, seed=20 + rid)
    return root


def run(*args) -> int:
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    return int(exc.value.code or 0)


def test_convert_and_dataset_are_byte_identical(tmp_path, raw3):
    assert run("-q", "convert", raw3, tmp_path / "loc") == 0
    assert run("-q", "convert", raw3, tmp_path / "ray", "--engine", "ray", "--workers", "2") == 0
    loc = tree_bytes(tmp_path / "loc")
    assert len(loc) == 3 * 5 and tree_bytes(tmp_path / "ray") == loc  # 3 x (4 Parquet files + 1 MCAP)

    assert run("-q", "dataset", tmp_path / "loc", tmp_path / "dl", "--seed", "5") == 0
    assert (
        run(
            "-q",
            "dataset",
            tmp_path / "ray",
            tmp_path / "dr",
            "--seed",
            "5",
            "--engine",
            "ray",
            "--workers",
            "2",
        )
        == 0
    )
    dl = tree_bytes(tmp_path / "dl")
    assert "samples.parquet" in dl and tree_bytes(tmp_path / "dr") == dl


@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_replay_cv_and_tiny_llm_identical(tmp_path, raw3):
    from samllm.engine.replay import plan_replays, run_replays

    conv = tmp_path / "conv"
    assert run("-q", "convert", raw3, conv, "--to", "mcap") == 0
    assert run("-q", "replay", conv, tmp_path / "cl/", "--predictor", "cv", "--mode", "stream") == 0
    assert (
        run(
            "-q",
            "replay",
            conv,
            tmp_path / "cr/",
            "--predictor",
            "cv",
            "--mode",
            "stream",
            "--engine",
            "ray",
            "--workers",
            "2",
        )
        == 0
    )
    for rid in ("01", "02", "03"):
        a = mcap_content(tmp_path / "cl" / f"{rid}.mcap")
        assert len(a["messages"]) > 500 and mcap_content(tmp_path / "cr" / f"{rid}.mcap") == a

    logs = [conv / "01.mcap", conv / "03.mcap"]
    for name in ("local", "ray"):
        with get_engine(name, workers=2 if name == "ray" else None) as engine:
            plan = plan_replays(logs, tmp_path / f"llm_{name}/")
            out = run_replays(engine, plan, "llm", TINY_LLM, "events", 0.4, 4, 5)
        assert [o.value.predictions for o in out] == [5, 5]
    for rid in ("01", "03"):
        a = mcap_content(tmp_path / "llm_local" / f"{rid}.mcap")
        preds = [p for t, *_, d in a["messages"] if t == "/samllm/prediction" for p in d["predictions"]]
        assert len(preds) == 5 and {p["predictor"] for p in preds} == {"llm"}
        assert mcap_content(tmp_path / "llm_ray" / f"{rid}.mcap") == a


@pytest.mark.slow  # > 5 s (the durations list of a full run)
def test_killed_task_worker_and_killed_actor_still_give_local_output(tmp_path, raw3):
    from samllm.engine.jobs import convert_one, make_predictor, replay_one, source_tasks

    def tasks(outdir):
        return [Task(t.name, (*t.args, outdir, "mcap", True, [raw3])) for t in source_tasks(raw3)]

    with get_engine("local") as engine:
        engine.map(convert_one, tasks(tmp_path / "loc"))
    with get_engine("ray", workers=2) as engine:
        marker = str(tmp_path / "killed-task")
        out = engine.map(
            kill_once, [Task(t.name, (marker, convert_one, *t.args)) for t in tasks(tmp_path / "ray")]
        )
    assert all(o.ok for o in out), [o.error for o in out]
    assert Path(marker).is_file()  # one worker did die
    assert tree_bytes(tmp_path / "ray") == tree_bytes(tmp_path / "loc")

    logs = sorted((tmp_path / "loc").glob("*.mcap"))
    args = [(log, tmp_path / "rl" / log.name, "stream", 0.4, 32, None) for log in logs]
    (tmp_path / "rl").mkdir()
    (tmp_path / "rr").mkdir()
    setup = Setup(make_predictor, ("cv", {}))
    with get_engine("local") as engine:
        engine.map(replay_one, [Task(log.stem, a) for log, a in zip(logs, args, strict=True)], setup=setup)
    marker = str(tmp_path / "killed-actor")
    with get_engine("ray", workers=2) as engine:
        out = engine.map(
            kill_once_stateful,
            [
                Task(log.stem, (marker, replay_one, log, tmp_path / "rr" / log.name, *a[2:]))
                for log, a in zip(logs, args, strict=True)
            ],
            setup=setup,
        )
    assert all(o.ok for o in out), [o.error for o in out]
    assert Path(marker).is_file()
    for log in logs:
        assert mcap_content(tmp_path / "rr" / log.name) == mcap_content(tmp_path / "rl" / log.name)


def test_failed_recording_on_ray_is_named_and_the_others_finish(tmp_path, raw3, capsys):
    src = tmp_path / "raw"
    src.mkdir()
    for p in raw3.iterdir():
        (src / p.name).write_bytes(p.read_bytes())
    (src / "03_recordingMeta.csv").write_text("id,frameRate\n3,25\n")  # lane markings missing
    assert run("-q", "convert", src, tmp_path / "out", "--to", "mcap", "--engine", "ray") == 1
    err = capsys.readouterr().err
    assert "1 of 3 recording(s) failed" in err and "  03: " in err and "03_recordingMeta.csv" in err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["01.mcap", "02.mcap"]
