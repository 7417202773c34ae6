"""Benchmark: intention and trajectory errors per lane-change phase on held-out simulated recordings with
real-traffic variety (issue: a shipped model that generalises to real traffic).

The held-out dataset is built with `samllm dataset --lc-offsets 0,0.5,1,1.5,2`: every lane change is
sampled at the boundary crossing (the paper's protocol) and up to 2 s before it (as real LC-LLM scenes
are). Every predictor sees the same samples (at most --per-class of each true intention per phase, first in
table order); baselines and adapters are measured in this run. Printed per predictor, for both protocols
(crossing only: phase 0 + keep; all phases): intention accuracy overall and per class, lane-change lateral
RMSE at 1-4 s, keep-lane longitudinal RMSE at 4 s; then lane-change accuracy per phase; then (--natural N)
the same predictors on N samples evenly spaced over the whole dataset in its natural class mix (mostly
keep-lane, as traffic is), where keep-lane false alarms show: the per-phase set holds only --per-class keep
samples.

    python bench/phases.py --dataset data/varied/ds-heldout --adapter adapters/smollm2-135m-sam \
        [--adapter NEW_ADAPTER ...] [--per-class 24] [--natural 300] [--keep-bias B ...] \
        [--out bench-out/phases]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from samllm.vocab import INTENTION_NAMES

CLASSES = INTENTION_NAMES


def _write(table: pa.Table, dest: Path) -> tuple[Path, pa.Table]:
    """`table` as the samples of a dataset folder `dest`: (the folder, the table)."""
    dest.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, dest / "samples.parquet")
    return dest, table


def pick(table: pa.Table, per_class: int, dest: Path) -> tuple[Path, pa.Table]:
    """A dataset folder with at most `per_class` samples of each (intention, phase), first in table order."""
    intent = table.column("intention").to_pylist()
    phase = table.column("lc_offset_s").to_pylist()
    seen: dict = {}
    rows = []
    for i, key in enumerate(zip(intent, phase, strict=True)):
        if seen.get(key, 0) < per_class:
            seen[key] = seen.get(key, 0) + 1
            rows.append(i)
    return _write(table.take(pa.array(rows)), dest)


def pick_natural(table: pa.Table, n: int, dest: Path) -> tuple[Path, pa.Table]:
    """A dataset folder with `n` samples evenly spaced over the whole table (its natural class mix), the
    samples `samllm predict --split all --limit n` takes."""
    from samllm.samples.subset import evenly_spaced

    return _write(table.take(pa.array(evenly_spaced(table.num_rows, n))), dest)


def figures(pred_path: Path, samples: pa.Table, crossing_only: bool) -> dict:
    """evaluate() figures of one protocol, plus lane-change accuracy per phase."""
    from samllm.evaluate.load import from_predictions
    from samllm.evaluate.metrics import evaluate

    pred = pq.read_table(pred_path)
    if crossing_only:
        ok = pc.or_kleene(
            pc.is_null(samples.column("lc_offset_s")), pc.equal(samples.column("lc_offset_s"), 0.0)
        )
        keep_ids = set(samples.filter(ok).column("sample_id").to_pylist())
        pred = pred.filter(pa.array([s in keep_ids for s in pred.column("sample_id").to_pylist()]))
    tmp = pred_path.with_name(pred_path.stem + (".crossing" if crossing_only else ".all") + ".parquet")
    pq.write_table(pred, tmp)
    ev = evaluate(from_predictions(tmp, samples))
    pos = {s: i for i, s in enumerate(samples.column("sample_id").to_pylist())}
    idx = np.array([pos[s] for s in pred.column("sample_id").to_pylist()], dtype=np.int64)
    truth = samples.column("intention").to_numpy()[idx]
    phase = np.asarray(samples.column("lc_offset_s").to_pylist(), dtype=object)[idx]
    got = pred.column("intention").fill_null(-1).to_numpy()
    per_phase = {}
    for o in sorted({p for p in phase if p is not None}):
        m = np.array([p == o for p in phase]) & (truth > 0)
        per_phase[f"{o:g}"] = {
            "n": int(m.sum()),
            "acc": float(np.mean(got[m] == truth[m])) if m.any() else None,
        }
    ev["lc_accuracy_by_phase"] = per_phase
    return ev


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dataset", type=Path, required=True, help="held-out dataset built with --lc-offsets")
    ap.add_argument("--adapter", type=Path, action="append", default=[], help="adapter(s) to compare")
    ap.add_argument("--per-class", type=int, default=24, help="samples per (intention, phase)")
    ap.add_argument("--natural", type=int, default=300, help="samples in the natural mix (0: none)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("bench-out/phases"))
    ap.add_argument(
        "--keep-bias",
        type=float,
        action="append",
        default=None,
        help="the llm predictor's keep_bias (repeat to compare several; default 0)",
    )
    args = ap.parse_args()
    from samllm.predictors.run import run_predict

    args.out.mkdir(parents=True, exist_ok=True)
    table = pq.read_table(args.dataset / "samples.parquet" if args.dataset.is_dir() else args.dataset)
    ds, samples = pick(table, args.per_class, args.out / "testset")
    nat, nat_samples = (None, None)
    if args.natural > 0:
        nat, nat_samples = pick_natural(table, args.natural, args.out / "natural")
    runs = [("cv", "cv", {}), ("ca", "ca", {})]
    runs += [
        (
            f"llm:{a.name}" + (f"@keep{b:+g}" if b else ""),
            "llm",
            {"adapter": a, "batch_size": args.batch_size, "threads": args.threads, "keep_bias": b},
        )
        for a in args.adapter
        for b in args.keep_bias or [0.0]
    ]
    res: dict = {
        "date": time.strftime("%Y-%m-%d"),
        "dataset": str(args.dataset),
        "samples": samples.num_rows,
        "runs": {},
    }
    for name, pred, opts in runs:
        path = args.out / f"{name.replace(':', '_')}.parquet"
        t0 = time.perf_counter()
        summary = run_predict(ds, pred, path, split="all", **opts)
        res["runs"][name] = {
            "wall_s": time.perf_counter() - t0,
            "parse_rate": summary["parse_rate"],
            "crossing": figures(path, samples, True),
            "all": figures(path, samples, False),
        }
        if nat is not None:
            npath = args.out / f"{name.replace(':', '_')}.natural.parquet"
            run_predict(nat, pred, npath, split="all", **opts)
            res["runs"][name]["natural"] = figures(npath, nat_samples, False)
        report_one(name, res["runs"][name])
    (args.out / "results.json").write_text(json.dumps(res, indent=2, default=float))


def _f(v, d=3) -> str:
    return "  -  " if v is None else f"{v:.{d}f}"


def report_one(name: str, r: dict) -> None:
    for proto in ("crossing", "all"):
        ev = r[proto]
        c = ev["classes"]
        lc_lat = [
            (_f(a), _f(b)) for a, b in zip(c["left"]["lat_rmse_at"], c["right"]["lat_rmse_at"], strict=True)
        ]
        print(
            f"{name:<28} {proto:<8} n={ev['samples']:<4} acc {_f(ev['overall_accuracy'])} "
            + " ".join(f"{k} {_f(c[k]['accuracy'])}" for k in CLASSES)
            + f" | LC lat@4 {_f(ev['lc_lat_rmse_last'])} (left/right @1-4 s: {lc_lat})"
            + f" | keep lon@4 {_f(c['keep']['lon_rmse_at'][-1])}"
        )
    if "natural" in r:
        ev = r["natural"]
        c = ev["classes"]
        per = [c[k]["accuracy"] for k in CLASSES if c[k]["accuracy"] is not None]
        print(
            f"{name:<28} {'natural':<8} n={ev['samples']:<4} acc {_f(ev['overall_accuracy'])} "
            + " ".join(f"{k} {_f(c[k]['accuracy'])} (n={c[k]['n']})" for k in CLASSES)
            + f" | mean per class {_f(float(np.mean(per)) if per else None)}"
            + f" | keep lon@4 {_f(c['keep']['lon_rmse_at'][-1])}"
        )
    print(
        f"{'':<28} LC accuracy by phase (s before crossing): "
        + ", ".join(f"{k}: {_f(v['acc'])} (n={v['n']})" for k, v in r["all"]["lc_accuracy_by_phase"].items())
    )


if __name__ == "__main__":
    main()
