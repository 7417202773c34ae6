"""Source plug-ins (issue 25): a source installed through the `samllm.sources` entry-point group (a real
dist-info on sys.path, as pip would leave it) is found in its order, declares its options, plans its own
tasks and works in convert, dataset and replay with the local engine (the Ray engine:
tests/engine/test_source_plugins_ray.py); the one folder rule; the registry's error paths."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from samllm import sources
from samllm.cli.main import main
from samllm.converters.converted_source import converted_entries
from samllm.errors import SourceError, SourceNotFound
from samllm.store import save_mcap, save_parquet
from tests.toy_source_plugin import write_toy

TOY_ENTRY_POINT = "toy = tests.toy_source_plugin:ToySource"


def install(site: Path, name: str, lines: str) -> Path:
    """A dist-info `name-0.1.dist-info` with `lines` in its samllm.sources entry points, under `site`."""
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(f"[samllm.sources]\n{lines}\n", encoding="utf-8")
    return site


@pytest.fixture()
def fresh_registry(monkeypatch):
    """The registry as a new process starts it (entry points not read yet); restored afterwards."""
    monkeypatch.setattr(sources, "_SOURCES", [])
    monkeypatch.setattr(sources, "_loaded", False)


@pytest.fixture()
def toy_installed(tmp_path, monkeypatch, fresh_registry) -> Path:
    site = install(tmp_path / "site", "toy-samllm", TOY_ENTRY_POINT)
    monkeypatch.syspath_prepend(str(site))
    return site


@pytest.fixture()
def toys(tmp_path) -> Path:
    """drive.toys/ with two toy recordings, a and b."""
    write_toy(tmp_path / "drive.toys" / "a.csv", seed=1)
    write_toy(tmp_path / "drive.toys" / "b.csv", seed=2)
    return tmp_path / "drive.toys"


def run(*args) -> int:
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    return exc.value.code


def test_the_plugin_is_found_in_its_order_and_plans_picklable_tasks(toy_installed, toys):
    assert sources.source_names() == ("converted", "highD", "rosbag", "NGSIM", "toy", "folder")
    assert sources.detect(toys) == "toy" and len(sources.open_recordings(toys)) == 2
    tasks = sources.plan(toys, toy_prefix="run_")
    assert [t.name for t in tasks] == ["run_a", "run_b"] and {t.source for t in tasks} == {"toy"}
    # what an engine sends to a worker: the task alone, read back by the source it names
    (rec,) = sources.load_task(pickle.loads(pickle.dumps(tasks[1])))
    assert rec.recording_id == "run_b" and rec.tracks.num_rows == 3 * 121 and rec.agents.num_rows == 3
    assert rec.agents.column("num_lane_changes").to_pylist() == [0, 1, 0]  # car 2 changes lane


def test_convert_dataset_and_replay_read_the_plugin(toy_installed, toys, tmp_path, capsys):
    assert run("convert", toys, tmp_path / "out", "--toy-prefix", "run_", "--to", "mcap") == 0
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["run_a.mcap", "run_b.mcap"]
    (rec,) = sources.open_recordings(tmp_path / "out" / "run_b.mcap")
    assert rec.recording_id == "run_b" and rec.tracks.num_rows == 3 * 121
    capsys.readouterr()
    assert run("info", toys, "--check", "--toy-prefix", "i_") == 0 and run("stats", toys, "--json") == 0
    out = capsys.readouterr().out
    assert "i_a" in out and "i_b" in out and '"lane_changes"' in out
    assert run("convert", "--help") == 0
    assert "--toy-prefix TEXT" in capsys.readouterr().out  # the plug-in's option is in convert's help

    assert run("dataset", toys, tmp_path / "ds", "--toy-prefix", "p_") == 0  # dataset takes them too
    stats = json.loads((tmp_path / "ds" / "stats.json").read_text())
    assert stats["recordings"] == 2 and stats["by_intention"]["left"] == 2  # one lane change per file
    samples = pq.read_table(tmp_path / "ds" / "samples.parquet", columns=["recording_id"])
    assert set(samples.column("recording_id").to_pylist()) == {"p_a", "p_b"}
    capsys.readouterr()

    assert run("replay", toys, tmp_path / "rep", "--predictor", "cv", "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    assert [Path(r["out"]).name for r in doc["recordings"]] == ["a.mcap", "b.mcap"]
    assert all(r["predictions"] > 0 for r in doc["recordings"])
    assert doc["recordings"][0]["log"] == str(toys / "a.csv")


def test_an_option_of_another_source_is_refused_by_name(toy_installed, toys, tmp_path, capsys):
    assert run("convert", toys, tmp_path / "out", "--rate", "10") == 2
    err = capsys.readouterr().err
    assert "--rate is not an option of toy drives" in err and "it is for: rosbag" in err
    assert run("dataset", toys, tmp_path / "ds", "--recordings", "1") == 2
    assert "--recordings is not an option of toy drives" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "ds").exists()
    with pytest.raises(SourceError, match="several inputs are read as one recording only by sources"):
        sources.plan([toys, toys])


def test_a_broken_plugin_is_named_not_a_traceback(tmp_path, monkeypatch, fresh_registry, toys, capsys):
    site = install(tmp_path / "site", "broken-samllm", "broken = no_such_module_anywhere:Source")
    monkeypatch.syspath_prepend(str(site))
    for _ in range(2):  # and again on the next call: never a registry without it
        with pytest.raises(
            SourceError, match=r"plug-in 'broken' \(no_such_module_anywhere:Source, from broken-samllm"
        ):
            sources.source_names()
    assert run("convert", toys, tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert "ModuleNotFoundError" in err and "fix or uninstall broken-samllm" in err and "Traceback" not in err
    assert run("--help") == 0  # the commands that read no inputs still work


@pytest.mark.parametrize(
    "line,message",
    [
        ("toy2 = tests.toy_source_plugin:ToySource", "names itself 'toy'"),
        ("thing = pathlib:PurePath", "is not a samllm source"),
        ("gone = tests.toy_source_plugin:NoSuchSource", "cannot be loaded: AttributeError"),
    ],
)
def test_entry_points_that_are_no_source(tmp_path, monkeypatch, fresh_registry, line, message):
    monkeypatch.syspath_prepend(str(install(tmp_path / "site", "odd-samllm", line)))
    with pytest.raises(SourceError, match=message):
        sources.detect(tmp_path)


def test_two_sources_of_one_name_are_refused(tmp_path, monkeypatch, fresh_registry):
    install(tmp_path / "site", "toy-a", TOY_ENTRY_POINT)
    monkeypatch.syspath_prepend(str(install(tmp_path / "site", "toy-b", TOY_ENTRY_POINT)))
    with pytest.raises(
        SourceError, match="two installed packages declare the input source 'toy' .toy-a and toy-b"
    ):
        sources.source_names()


def test_without_the_builtin_entry_points_the_reinstall_is_asked_for(monkeypatch, fresh_registry):
    import importlib.metadata

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [])
    with pytest.raises(SourceError, match=r"no built-in input source.*pip install -e \."):
        sources.detect(Path("."))


def test_a_programmatic_source_is_named_when_a_worker_does_not_know_it(fresh_registry):
    with pytest.raises(SourceError, match="register it through the samllm.sources entry points"):
        sources.get_source("toy")


# --- the one folder rule ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    from samllm.synthetic import write_synthetic_highd

    raw = write_synthetic_highd(
        tmp_path_factory.mktemp("raw"), recording_id=1, num_vehicles=6, num_frames=200
    )
    return sources.load_recording(raw)


def test_folder_rule_one_recording_per_name_parquet_first(rec, tmp_path):
    conv = tmp_path / "conv"
    save_parquet(rec, conv / "01")  # convert --to both: 01/ and 01.mcap are one recording
    save_mcap(rec, conv / "01.mcap")
    save_mcap(rec, conv / "02.mcap")  # only an MCAP
    save_parquet(rec, conv / "03")  # only a Parquet folder
    (conv / "04.mcap").write_bytes(b"not an mcap")  # not a recording: passed over
    save_parquet(rec, conv / ".hidden")
    (conv / "stats.json").write_text("{}")
    assert [p.name for p in converted_entries(conv)] == ["01", "02.mcap", "03"]
    # the same rule for the sources, the engines' plan and replay's inputs
    assert sources.detect(conv) == "folder" and len(sources.open_recordings(conv)) == 3
    assert [(t.name, t.input.name) for t in sources.plan(conv)] == [
        ("01", "01"),
        ("02", "02.mcap"),
        ("03", "03"),
    ]
    from samllm.engine.jobs import replay_inputs

    assert [item.input.name for _, item in replay_inputs([conv])] == ["01", "02.mcap", "03"]
    assert converted_entries(conv / "01") == [] and sources.detect(conv / "01") == "converted"


def test_a_folder_of_one_recording_replays_into_its_id(rec, tmp_path):
    from samllm.engine.replay import plan_replays

    save_mcap(rec, tmp_path / "conv" / "01.mcap")
    plan = plan_replays([tmp_path / "conv"], tmp_path / "out")
    assert not plan.single and [d.name for _, d in plan.jobs] == ["01.mcap"]
    plan = plan_replays([tmp_path / "conv" / "01.mcap"], tmp_path / "one.mcap")
    assert plan.single and plan.jobs == [(tmp_path / "conv" / "01.mcap", tmp_path / "one.mcap")]


def test_a_folder_with_no_recording_says_what_it_is_not(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="not a recognised source: expected converted samllm recordings"):
        sources.detect(tmp_path / "empty")
    with pytest.raises(SourceNotFound):
        sources.plan(tmp_path / "nothing")


def test_replay_of_a_dataset_folder_is_one_output_per_recording(tmp_path, capsys):
    """replay plans through the source, so a highD dataset folder (no converted recordings in it) replays
    recording by recording, as a folder of converted recordings does."""
    from samllm.synthetic import write_synthetic_highd

    for rid in (1, 2):
        write_synthetic_highd(tmp_path / "raw", recording_id=rid, num_vehicles=6, num_frames=200, seed=rid)
    assert run("replay", tmp_path / "raw", tmp_path / "rep", "--predictor", "cv", "--mode", "stream") == 0
    assert sorted(p.name for p in (tmp_path / "rep").iterdir()) == ["01.mcap", "02.mcap"]
    (rec,) = sources.open_recordings(tmp_path / "rep" / "02.mcap")
    assert rec.recording_id == "02"
