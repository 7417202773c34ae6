"""Property-based fuzzing of every reader (issue 24): highD CSV (tracks, tracksMeta, recordingMeta), NGSIM
(both kinds), MCAP
bytes and JSON payloads, converted Parquet folders (recording.json and table cells), LC-LLM text and adapter
cards. Each reader either returns or raises a SamllmError; anything else is a finding (Hypothesis prints
the smallest input it found).

Budget: `SAMLLM_FUZZ_SECONDS` per target (CI's `make fuzz` gives each 60 s); without it each target runs a
short fixed number of examples so `make test` stays quick. The stored corpus is the `@example`s: each case
of the issue-24 campaign that was a traceback, replayed on every run.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from samllm.errors import SamllmError  # noqa: E402
from tests.fuzz import targets as T  # noqa: E402
from tests.highd_fixture import write_tiny  # noqa: E402

BUDGET_S = float(os.environ.get("SAMLLM_FUZZ_SECONDS", "0") or 0)
QUICK_EXAMPLES = int(os.environ.get("SAMLLM_FUZZ_EXAMPLES", "30"))
SETTINGS = dict(
    deadline=None,
    database=None,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
    ],
)


def run_budgeted(test) -> None:
    """Run the Hypothesis test `test` once (quick mode), or again and again with fresh random draws until
    `SAMLLM_FUZZ_SECONDS` have passed; prints how many examples ran."""
    if BUDGET_S <= 0:
        settings(max_examples=QUICK_EXAMPLES, **SETTINGS)(test)()
        return
    end, rounds = time.monotonic() + BUDGET_S, 0
    budgeted = settings(max_examples=200, **SETTINGS)(test)
    while time.monotonic() < end:
        budgeted()  # a fresh random search each time (no example database)
        rounds += 1
    print(f"{test.__name__}: {rounds} rounds of up to 200 examples in {BUDGET_S:.0f} s, no finding")


def holds(read, path: Path) -> None:
    """The property: `read(path)` returns or raises a SamllmError naming a path."""
    try:
        read(path)
    except SamllmError:
        pass


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """Valid seed inputs, written once: a tiny highD recording, its MCAP and Parquet forms, LC-LLM records,
    a copy of the shipped adapter."""
    from samllm.sources import open_recordings
    from samllm.store import save_mcap, save_parquet
    from tests.lcllm_fixture import RECORDS

    root = tmp_path_factory.mktemp("seeds")
    prefix = write_tiny(root / "raw")  # raw/07 (the recording's prefix)
    raw = prefix.parent
    (rec,) = list(open_recordings(prefix))
    out = {
        "raw": raw,
        "files": {p.name: p.read_bytes() for p in raw.iterdir()},
        "mcap": save_mcap(rec, root / "07.mcap"),
        "parquet": save_parquet(rec, root / "pq" / "07"),
        "records": RECORDS,
    }
    try:
        out["adapter"] = T.adapter_copy(root / "adapter")
        out["adapter_files"] = {
            n: (out["adapter"] / n).read_bytes() for n in ("samllm_adapter.json", "adapter_config.json")
        }
    except Exception:  # no shipped adapter or no llm extra: that target skips
        out["adapter"] = None
    return out


def _fresh(tmp_path: Path, name: str) -> Path:
    d = tmp_path / name
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    return d


# --- highD CSV ---


def test_fuzz_highd_csv(seeds, tmp_path):
    """Edits of the three CSV files of a highD recording (tracks, tracksMeta, recordingMeta)."""
    tables = ["tracks", "tracksMeta", "recordingMeta"]
    # (lines, fields) per file, for the edits to aim at real cells
    shape = {
        t: (d.count(b"\n") + 1, d.split(b"\n")[0].count(b",") + 1)
        for t, d in ((t, seeds["files"][f"07_{t}.csv"]) for t in tables)
    }
    edit = st.sampled_from(tables).flatmap(lambda t: st.tuples(st.just(t), T.csv_edit(*shape[t])))

    @given(st.lists(edit, min_size=1, max_size=3))
    @example([("recordingMeta", ("cell", 1, 0, "inf"))])  # recordingMeta id inf: OverflowError
    @example([("recordingMeta", ("cell", 1, 2, "1e400"))])
    @example([("recordingMeta", ("cell", 1, 1, "1e-300"))])  # frame rate 1e-300
    @example([("recordingMeta", ("cell", 1, 13, "1e308;1.7e308"))])  # markings at the edge of float
    @example([("tracks", ("cell", 1, 2, "1\udcff2"))])  # a non-UTF-8 byte in a numeric cell: ArrowInvalid
    @example([("tracks", ("cell", 1, 1, "0"))])  # vehicle id 0
    @example([("tracks", ("cell", 1, 1, "9223372036854775807"))])  # id int64 max: OverflowError
    @example([("tracksMeta", ("cell", 1, 0, "-1"))])
    @example([("tracks", ("cell", 0, 0, "0\r"))])  # found by this fuzzer: csv.Error on a CR in the header
    def fuzz(edits):
        d = _fresh(tmp_path, "raw")
        for n, b in seeds["files"].items():
            (d / n).write_bytes(b)
        for table, e in edits:
            f = d / f"07_{table}.csv"
            f.write_bytes(T.apply_csv_edit(f.read_bytes(), e))
        holds(T.read_highd, d / "07")

    run_budgeted(fuzz)


# --- NGSIM (issue 25) ---


@pytest.mark.parametrize("kind", ["csv", "txt"])
def test_fuzz_ngsim(kind, tmp_path):
    """Edits of an NGSIM file of either kind (the CSV export with header, the whitespace .txt): cells
    replaced (the .txt's cells are spliced as bytes), lines dropped, duplicated or cut, bytes spliced."""
    from samllm.sources import open_recordings
    from tests.ngsim_fixture import traffic_rows, write_csv, write_txt

    seed_dir = _fresh(tmp_path, "seed")
    name = "export.csv" if kind == "csv" else "trajectories-0750am.txt"
    write = write_csv if kind == "csv" else write_txt
    good = write(seed_dir / name, traffic_rows(frames=40, per_lane=2)).read_bytes()
    shape = (good.count(b"\n") + 1, good.split(b"\n")[1].count(b",") + 1 if kind == "csv" else 1)

    @given(st.lists(T.csv_edit(*shape), min_size=1, max_size=3))
    def fuzz(edits):
        d = _fresh(tmp_path, "us-101")
        data = good
        for e in edits:
            data = T.apply_csv_edit(data, e)
        (d / name).write_bytes(data)

        def read(path: Path) -> None:
            for _ in open_recordings(path):
                pass

        holds(read, d / name)

    run_budgeted(fuzz)


# --- MCAP ---


def test_fuzz_mcap_bytes(seeds, tmp_path):
    good = seeds["mcap"].read_bytes()

    @given(
        st.lists(
            st.tuples(st.integers(0, len(good) - 1), st.binary(min_size=1, max_size=4)),
            min_size=1,
            max_size=4,
        )
    )
    @example([(len(good) // 2, b"9")])  # a changed digit inside a chunk
    def fuzz(edits):
        data = bytearray(good)
        for at, b in edits:
            data[at : at + len(b)] = b
        p = tmp_path / "x.mcap"
        p.write_bytes(bytes(data))
        holds(T.read_mcap_file, p)

    run_budgeted(fuzz)


def test_fuzz_mcap_json_payloads(seeds, tmp_path):
    @given(st.lists(T.mcap_tracks_edit(), min_size=1, max_size=3))
    @example([(0, None, "frame", None)])  # "frame": null: TypeError
    @example([(0, None, "frame", "a")])
    @example([(0, None, "frame", 3_000_000_000)])  # OverflowError
    @example([(0, 0, "x", float("nan"))])  # bare NaN, written into every output
    @example([(0, None, "agents", [])])
    @example(
        [(0, None, "agents", [None])]
    )  # found by this fuzzer: a bare null agent crashed pyarrow (SIGSEGV)
    def fuzz(edits):
        p = tmp_path / "good.mcap"
        shutil.copyfile(seeds["mcap"], p)
        for e in edits:
            T.rewrite_mcap(p, tmp_path / "x.mcap", T.edit_tracks(e))
            shutil.move(tmp_path / "x.mcap", p)
        holds(T.read_mcap_file, p)

    run_budgeted(fuzz)


# --- Parquet folders ---


def test_fuzz_recording_json(seeds, tmp_path):
    keys = [
        "recording_id",
        "frame_rate",
        "schema_version",
        "location_id",
        "num_frames",
        "duration_s",
        "source",
    ]

    @given(st.lists(st.tuples(st.sampled_from(keys), T.json_value()), min_size=1, max_size=3))
    @example([("num_frames", 10**30)])  # OverflowError
    @example([("frame_rate", 1e-300)])
    @example([("recording_id", "../x")])
    def fuzz(edits):
        d = tmp_path / "pq" / "07"
        if d.exists():
            shutil.rmtree(d)
        shutil.copytree(seeds["parquet"], d)
        for key, value in edits:
            T.set_json_field(d / "recording.json", [key], value)
        holds(T.read_parquet_folder, d)

    run_budgeted(fuzz)


def test_fuzz_parquet_cells(seeds, tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    base = pq.read_table(seeds["parquet"] / "tracks.parquet")
    cols = base.column_names

    @given(
        st.lists(
            st.tuples(
                st.sampled_from(cols), st.integers(0, base.num_rows - 1), st.sampled_from(T.HOSTILE_JSON[:15])
            ),
            min_size=1,
            max_size=3,
        )
    )
    @example([("x", 0, float("nan"))])
    @example([("frame", 0, -5000)])
    def fuzz(edits):
        d = tmp_path / "pq" / "07"
        if d.exists():
            shutil.rmtree(d)
        shutil.copytree(seeds["parquet"], d)
        t = base
        for col, row, value in edits:
            values = t.column(col).to_pylist()
            values[row] = value
            try:
                arr = pa.array(values, type=t.schema.field(col).type)
            except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError, TypeError):
                arr = pa.array([str(v) for v in values])  # a column of another type: the reader must say so
            t = t.set_column(cols.index(col), col, arr)
        pq.write_table(t, d / "tracks.parquet")
        holds(T.read_parquet_folder, d)

    run_budgeted(fuzz)


# --- LC-LLM ---


def test_fuzz_lcllm_text(seeds, tmp_path):
    from tests.lcllm_fixture import write_json

    records = seeds["records"]

    @given(st.lists(T.lcllm_edit(len(records)), min_size=1, max_size=3))
    @example([(1, 3, "1" + "0" * 400)])  # 400 digits: stored as inf
    @example([(1, 0, "70000")])
    def fuzz(edits):
        recs = list(records)
        for e in edits:
            recs = T.apply_lcllm_edit(recs, e)
        holds(T.read_lcllm, write_json(tmp_path / "x.json", recs))

    run_budgeted(fuzz)


def test_fuzz_lcllm_container(tmp_path):
    @given(T.json_value())
    @example([[[[[[[[[[]]]]]]]]]])
    @example({"val": [{"data_id": 2**70, "goal_label": None, "scenario": []}]})
    def fuzz(value):
        p = tmp_path / "x.json"
        p.write_bytes(json.dumps(value, ensure_ascii=False).encode("utf-8", "surrogateescape"))
        holds(T.read_lcllm, p)

    run_budgeted(fuzz)


# --- adapter cards ---


def test_fuzz_adapter_cards(seeds):
    """Fields of the adapter card (samllm_adapter.json) and of peft's adapter_config.json replaced."""
    folder = seeds["adapter"]
    if folder is None:
        pytest.skip("no shipped adapter or no llm extra")
    originals = {n: json.loads(b) for n, b in seeds["adapter_files"].items()}
    field = st.sampled_from(sorted(originals)).flatmap(
        lambda n: st.tuples(st.just(n), st.sampled_from(sorted(originals[n]) + ["config"]), T.json_value())
    )

    @given(st.lists(field, min_size=1, max_size=3))
    @example([("adapter_config.json", "r", "sixty-four")])
    @example([("adapter_config.json", "lora_alpha", [128])])
    @example([("samllm_adapter.json", "adapter_sha256", None)])
    @example([("samllm_adapter.json", "config", {"rank": 64})])  # no targets
    def fuzz(edits):
        objs = {n: dict(o) for n, o in originals.items()}
        for name, key, value in edits:
            objs[name][key] = value
        for n, o in objs.items():
            (folder / n).write_bytes(json.dumps(o, ensure_ascii=False).encode("utf-8", "surrogateescape"))
        holds(T.read_adapter, folder)

    run_budgeted(fuzz)


CORPUS = Path(__file__).parent / "corpus"


@pytest.mark.parametrize("case", sorted(p.name for p in CORPUS.glob("*.mcap")), ids=str)
def test_stored_corpus(case):
    """Inputs this harness found (kept as files): each is refused with a SamllmError, in-process (a crash
    here ends the test run)."""
    path = CORPUS / case
    read = {".mcap": T.read_mcap_file}[path.suffix]
    with pytest.raises(SamllmError):
        read(path)
