"""samllm.engine without Ray: the local engine's order and failure isolation, the engine options of the
commands, `samllm replay FOLDER OUTDIR/`, and the dataset's independence of the order recordings come in."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from samllm.engine import Outcome, Setup, Task, get_engine
from samllm.errors import SamllmError
from samllm.synthetic import write_synthetic_highd
from tests.engine_helpers import mcap_content, tree_bytes


def samllm(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "samllm.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


@pytest.fixture(scope="module")
def raw3(tmp_path_factory) -> Path:
    """Three small synthetic highD recordings (01, 02, 03) in one folder."""
    root = tmp_path_factory.mktemp("raw3")
    for rid in (1, 2, 3):
        write_synthetic_highd(root, recording_id=rid, num_vehicles=14, num_frames=700, seed=10 + rid)
    return root


def _square(x: int) -> int:
    if x == 3:
        raise SamllmError(f"recording {x} is bad")
    return x * x


def _add_state(state: int, x: int) -> int:
    return state + x


def test_local_engine_keeps_order_and_isolates_a_failure():
    seen: list[str] = []
    with get_engine("local") as engine:
        out = engine.map(
            _square, [Task(str(i), (i,)) for i in range(1, 6)], on_result=lambda o: seen.append(o.name)
        )
    assert [o.value for o in out] == [1, 4, None, 16, 25]
    assert [o.name for o in out if not o.ok] == ["3"] and out[2].error == "recording 3 is bad"
    assert seen == ["1", "2", "3", "4", "5"]


def test_local_engine_builds_setup_once_and_raises_a_single_failure():
    builds: list[int] = []

    def build() -> int:
        builds.append(1)
        return 100

    with get_engine("local") as engine:
        out = engine.map(_add_state, [Task("a", (1,)), Task("b", (2,))], setup=Setup(build))
        assert [o.value for o in out] == [101, 102] and builds == [1]
        with pytest.raises(SamllmError, match="recording 3 is bad"):  # one task: its error is the command's
            engine.map(_square, [Task("3", (3,))])


def test_local_engine_refuses_ray_options():
    with pytest.raises(SamllmError, match="--workers 2 needs --engine ray"):
        get_engine("local", workers=2)
    with pytest.raises(SamllmError, match="--address needs --engine ray"):
        get_engine("local", address="auto")
    with pytest.raises(SamllmError, match="unknown engine 'spark'"):
        get_engine("spark")


def test_ray_engine_without_ray_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(SamllmError, match=r"pip install -e '\.\[ray\]'"):
        get_engine("ray")


def test_cli_engine_ray_without_ray_is_exit_2(tmp_path, raw3):
    code = (
        "import sys; sys.modules['ray'] = None; from samllm.cli.main import main; "
        f"main(['convert', {str(raw3)!r}, {str(tmp_path / 'out')!r}, '--engine', 'ray'])"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "[ray]" in res.stderr and "not installed" in res.stderr
    assert not (tmp_path / "out").exists()


def test_convert_failed_recording_is_named_others_written_exit_1(tmp_path, raw3):
    src = tmp_path / "raw"
    src.mkdir()
    for p in raw3.iterdir():
        (src / p.name).write_bytes(p.read_bytes())
    bad = src / "02_tracks.csv"
    lines = bad.read_text().splitlines()
    lines[1] = lines[1].replace(",", ",oops,", 1)  # a row with one field too many
    bad.write_text("\n".join(lines) + "\n")
    res = samllm("convert", src, tmp_path / "out", "--to", "mcap")
    assert res.returncode == 1, res.stderr
    assert (
        "1 of 3 recording(s) failed" in res.stderr
        and "  02: " in res.stderr
        and "02_tracks.csv" in res.stderr
    )
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["01.mcap", "03.mcap"]


def test_replay_folder_into_outdir_equals_one_replay_per_file(tmp_path, raw3):
    conv = tmp_path / "conv"
    assert samllm("convert", raw3, conv, "--to", "mcap").returncode == 0
    res = samllm("replay", conv, tmp_path / "many/", "--predictor", "cv", "--mode", "stream", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert [Path(r["out"]).name for r in doc["recordings"]] == ["01.mcap", "02.mcap", "03.mcap"]
    total = sum(r["predictions"] for r in doc["recordings"])
    assert total > 100 and doc["evaluation"]["samples"] <= total
    one = samllm("replay", conv / "02.mcap", tmp_path / "one.mcap", "--predictor", "cv", "--mode", "stream")
    assert one.returncode == 0, one.stderr
    assert mcap_content(tmp_path / "one.mcap") == mcap_content(tmp_path / "many" / "02.mcap")


def test_replay_refuses_to_write_onto_its_inputs_and_many_into_one_file(tmp_path, raw3):
    conv = tmp_path / "conv"
    assert samllm("convert", raw3, conv, "--to", "mcap").returncode == 0
    before = tree_bytes(conv)
    res = samllm("replay", conv, conv, "--predictor", "cv")
    assert res.returncode == 2 and "would overwrite" in res.stderr
    res = samllm("replay", conv / "01.mcap", conv / "02.mcap", tmp_path / "x.mcap", "--predictor", "cv")
    assert res.returncode == 2 and "OUT must be a folder" in res.stderr
    assert tree_bytes(conv) == before and not (tmp_path / "x.mcap").exists()


def test_dataset_does_not_depend_on_the_order_recordings_are_sampled(raw3):
    from samllm.dataset import combine_samples
    from samllm.engine.jobs import sample_one, source_tasks
    from samllm.samples.config import SampleConfig

    cfg = SampleConfig(seed=7)
    sampled = [s for t in source_tasks(raw3) for s in sample_one(*t.args, cfg)]
    assert len(sampled) == 3
    a, _ = combine_samples(sampled, cfg)
    b, _ = combine_samples(sampled[::-1], cfg)
    assert a.num_rows > 20 and a.equals(b)
    assert set(a.column("split").to_pylist()) == {"train", "val", "test"}


def test_outcome_ok():
    assert Outcome("a", value=1).ok and not Outcome("a", error="x").ok


def test_ray_address_default_is_private_local_unless_ray_address_is_set(monkeypatch):
    from samllm.engine.ray_engine import resolve_address

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert resolve_address(None) == "local"
    monkeypatch.setenv("RAY_ADDRESS", "10.0.0.5:6379")
    assert resolve_address(None) == "10.0.0.5:6379"
    assert resolve_address("auto") == "auto"  # the option wins over the environment
