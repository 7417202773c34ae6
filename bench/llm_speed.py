"""LLM decoding speed (issue 15): the throughput table of bench/llm.py --speed.

Every variant decodes the same held-out prompts with the same model in the same process, in rounds that
interleave the variants (so a load change on a shared machine hits all of them alike); ratios are to the
plain decoder of the same run. Rows:
- main: the decoder samllm used before (transformers' generate, point-count constraint only);
- plain: samllm's loop, answer grammar forced, no optimisation (the reference of "same answers");
- prefix / fast-forward / sort / buffer cache / packed weights / packed gqa / drafts: one exact optimisation
  alone (drop finished: with the buffer cache it needs); all: every one together (the default), also at
  batch 16;
- float32 plain / all, int8 all: the same in float32 (when the main rows are bfloat16), and the default with
  torch dynamic int8 quantisation of the Linear layers (float32 model), compared with float32 plain;
- batch 1: plain and all with one prompt per batch (latency); "warm drafts": all, with the drafts table of a
  running predictor (filled from the answers of the other samples, never from the sample's own).
Every variant starts from an empty drafts table (the first answers of a run have nothing to draft from),
except "warm drafts".
Answers are compared with plain's text byte for byte; int8's accuracy (intention, lane-change lateral RMSE at
4 s) is set against the float32 decoder's on the same samples.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import time
from pathlib import Path


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _predictions(p, rows, gens):
    """Predictions of LLMPredictor `p` from generations (as p.predict builds them, one attempt)."""
    import inspect

    from samllm.prompts import parse_answer

    kw = (
        {"grid": p.grid}
        if "grid" in inspect.signature(parse_answer).parameters and hasattr(p, "grid")
        else {}
    )
    return [
        p._prediction(r, g, parse_answer(g.text, p.format, **kw), g.latency_s, 1)
        for r, g in zip(rows, gens, strict=True)
    ]


def _accuracy(p, rows, gens, out: Path, name: str) -> dict:
    """Intention accuracy and lane-change lateral RMSE at 4 s of generations `gens` on `rows`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from samllm.evaluate.load import from_predictions, load_samples
    from samllm.evaluate.metrics import evaluate
    from samllm.predictors.table import write_predictions

    out.mkdir(parents=True, exist_ok=True)
    write_predictions(out / f"{name}.parquet", _predictions(p, rows, gens), p.name, p.describe())
    pq.write_table(pa.Table.from_pylist(rows), out / "samples.parquet")
    ev = evaluate(from_predictions(out / f"{name}.parquet", load_samples(out)))
    return {
        "acc": ev["overall_accuracy"],
        "lc_lat4": ev["lc_lat_rmse_last"],
        "parse_failures": ev.get("parse_failures"),
    }


def speed_table(
    adapter: Path | None,
    rows: list[dict],
    out: Path,
    *,
    batch_size: int = 8,
    rounds: int = 1,
    threads: int | None = None,
    dtype: str = "auto",
    batch1: int = 8,
    int8: bool = True,
    **predictor_kw,
) -> dict:
    """Measure every variant on `rows`; returns the figures (printed by `print_speed`). `predictor_kw` go to
    every LLMPredictor (e.g. model/format for a smoke run on the tiny test model)."""
    import torch
    from hf_reference import generate_hf

    from samllm.models.constraints import PointCount
    from samllm.models.drafts import NgramDrafts
    from samllm.models.generate import PLAIN, PrefixCache, Speedups, generate
    from samllm.predictors.llm import LLMPredictor
    from samllm.prompts import build_prompt_messages

    if threads:
        torch.set_num_threads(threads)
    p = LLMPredictor(adapter=adapter, dtype=dtype, retries=0, batch_size=batch_size, **predictor_kw)
    tok = p.loaded.tokenizer
    prompts = [
        build_prompt_messages(r, p.format, p.prompt_style, *([p.grid] if hasattr(p, "grid") else []))
        for r in rows
    ]
    common = dict(max_new_tokens=p.max_new_tokens, probe_ids=p.digit_ids)
    cache = PrefixCache()  # shared by the prefix variants, as in a predictor: computed once per run

    tables: dict = {}  # variant -> its drafts table (acceptance figures)

    def ours(model, speed, bs=batch_size, n=None, name=None, warm=None):
        def fn():
            drafts = NgramDrafts()
            if warm is not None:  # the answers of the other samples, as a predictor has them later in a run
                for g in gens[warm][n:]:
                    drafts.update(drafts.track(list(g.token_ids)))
            tables[name] = drafts
            return generate(
                model,
                tok,
                prompts[:n],
                batch_size=bs,
                constraint=p.constraint,
                speedups=speed,
                prefix_cache=cache,
                drafts=drafts,
                **common,
            )

        return fn

    variants = {
        "main (transformers generate)": lambda: generate_hf(
            p.loaded.model,
            tok,
            prompts,
            batch_size=batch_size,
            constraint=PointCount(tok, p.constraint.k),
            **common,
        ),
        "plain": ours(p.loaded.model, PLAIN),
        "prefix cache": ours(p.loaded.model, dataclasses.replace(PLAIN, prefix_cache=True)),
        "fast-forward": ours(p.loaded.model, dataclasses.replace(PLAIN, fast_forward=True)),
        "sort by length": ours(p.loaded.model, dataclasses.replace(PLAIN, sort_by_length=True)),
        "buffer cache": ours(p.loaded.model, dataclasses.replace(PLAIN, buffer_cache=True)),
        "packed weights": ours(p.loaded.model, dataclasses.replace(PLAIN, pack_weights=True)),
        "packed gqa": ours(p.loaded.model, dataclasses.replace(PLAIN, packed_gqa=True)),
        "drafts": ours(p.loaded.model, dataclasses.replace(PLAIN, drafts=True), name="drafts"),
        "drop finished": ours(
            p.loaded.model, dataclasses.replace(PLAIN, buffer_cache=True, drop_finished=True)
        ),
        "all (default)": ours(p.loaded.model, Speedups(), name="all (default)"),
        "all, batch 16": ours(p.loaded.model, Speedups(), 16, name="all, batch 16"),
        "batch 1 plain": ours(p.loaded.model, PLAIN, 1, batch1),
        "batch 1 all": ours(p.loaded.model, Speedups(), 1, batch1, name="batch 1 all"),
        "batch 1 all, warm drafts": ours(
            p.loaded.model, Speedups(), 1, batch1, name="batch 1 all, warm drafts", warm="all (default)"
        ),
    }
    gens: dict = {}
    ours(p.loaded.model, Speedups(), batch_size, 2)()  # warm-up: first calls pay for kernel set-up
    res: dict = {
        "samples": len(rows),
        "batch_size": batch_size,
        "rounds": rounds,
        "dtype": p.loaded.dtype,
        "threads": torch.get_num_threads(),
        "cpu": _cpu_kind(),
        "load_before": _loadavg(),
        "runs": {},
    }
    for r in range(rounds):
        for name, fn in variants.items():
            c0, t0 = time.process_time(), time.perf_counter()
            gens[name] = fn()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            run = res["runs"].setdefault(name, {"wall": [], "cpu": []})
            run["wall"].append(wall / len(gens[name]))
            run["cpu"].append(cpu / len(gens[name]))
            if name == "plain" and r == 0:
                res["peak_rss_mb_after_plain"] = _peak_rss_mb()
            print(f"  round {r + 1} {name:<30} {wall / len(gens[name]):7.3f} s/sample", flush=True)
    res["peak_rss_mb_after_exact"] = _peak_rss_mb()
    res["drafts"] = {k: {"proposed": t.proposed, "accepted": t.accepted} for k, t in tables.items()}
    for name, g in gens.items():
        ref = gens["batch 1 plain"] if name.startswith("batch 1") else gens["plain"]
        res["runs"][name]["same_text"] = sum(a.text == b.text for a, b in zip(g, ref, strict=False))
        res["runs"][name]["n"] = len(g)
        res["runs"][name]["tokens"] = sum(len(x.token_ids) for x in g) / len(g)
    res["accuracy"] = {}
    try:
        res["accuracy"][p.loaded.dtype] = _accuracy(p, rows, gens["all (default)"], out, "all")
    except Exception as exc:  # keep the timings of a long run even if the evaluation breaks
        res["accuracy_error"] = repr(exc)
    (out / "speed.json").write_text(json.dumps(res, indent=2, default=float))
    if int8:
        ref = (
            p
            if p.loaded.dtype == "float32"
            else LLMPredictor(adapter=adapter, dtype="float32", retries=0, **predictor_kw)
        )
        q = LLMPredictor(adapter=adapter, retries=0, quantize="int8", batch_size=batch_size, **predictor_kw)
        fp = {
            "float32 plain": lambda: generate(
                ref.loaded.model,
                tok,
                prompts,
                batch_size=batch_size,
                constraint=p.constraint,
                speedups=PLAIN,
                **common,
            ),
            "float32 all": lambda: generate(
                ref.loaded.model,
                tok,
                prompts,
                batch_size=batch_size,
                constraint=p.constraint,
                prefix_cache=PrefixCache(),
                **common,
            ),
            "int8 all": lambda: generate(
                q.loaded.model,
                tok,
                prompts,
                batch_size=batch_size,
                constraint=p.constraint,
                prefix_cache=PrefixCache(),
                **common,
            ),
        }
        same = {"float32 plain": "plain", "float32 all": "all (default)"}
        for r in range(rounds):
            for name, fn in fp.items():
                if ref is p and name in same:  # the model of the main rows is already float32
                    gens[name] = gens[same[name]]
                    res["runs"][name] = dict(res["runs"][same[name]])
                    continue
                c0, t0 = time.process_time(), time.perf_counter()
                gens[name] = fn()
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                run = res["runs"].setdefault(name, {"wall": [], "cpu": []})
                run["wall"].append(wall / len(gens[name]))
                run["cpu"].append(cpu / len(gens[name]))
                print(f"  round {r + 1} {name:<30} {wall / len(gens[name]):7.3f} s/sample", flush=True)
        for name in fp:
            res["runs"][name]["same_text"] = sum(
                a.text == b.text for a, b in zip(gens[name], gens["float32 plain"], strict=True)
            )
            res["runs"][name]["n"] = len(gens[name])
            res["runs"][name]["tokens"] = sum(len(x.token_ids) for x in gens[name]) / len(rows)
        try:
            res["accuracy"]["float32"] = _accuracy(ref, rows, gens["float32 all"], out, "fp32")
            res["accuracy"]["int8"] = _accuracy(q, rows, gens["int8 all"], out, "int8")
        except Exception as exc:
            res["accuracy_error"] = repr(exc)
    res["load_after"] = _loadavg()
    return res


def _loadavg() -> list[float]:
    import os

    return [round(x, 2) for x in os.getloadavg()]


def _cpu_kind() -> str:
    """The CPU's kind as the tables name it: model, vector flags, torch's kernel level, bf16 (native,
    emulated or none; samllm.models.capability), so figures are quoted per CPU kind."""
    import platform

    from samllm.models.capability import describe

    d = describe()
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), model)
    except OSError:
        pass
    flags = " ".join(d["flags"]) or "no AVX2"  # type: ignore[arg-type]
    return f"{model}; {flags}; torch {d['torch_capability']}; bf16 {d['bf16']}"


def print_speed(res: dict) -> None:
    """The throughput table: s/sample (median over rounds), samples/min, ratio to plain, same answers."""
    import statistics

    runs = res["runs"]

    def med(name, key="wall"):
        return statistics.median(runs[name][key])

    print(
        f"\nLLM decoding speed: {res['samples']} held-out samples, batch {res['batch_size']}, "
        f"{res['rounds']} "
        f"round(s), dtype {res['dtype']}, {res['threads']} threads, load {res['load_before']} -> "
        f"{res['load_after']}"
    )
    if res.get("cpu"):
        print(f"CPU: {res['cpu']}")
    print(
        f"{'variant':<30} {'s/sample':>9} {'CPU s':>7} {'smp/min':>8} {'x plain':>8} {'x main':>7} "
        f"{'tokens':>7} {'same text':>10}"
    )
    for name, run in runs.items():
        base = "batch 1 plain" if name.startswith("batch 1") else "plain"
        if name.startswith(("float32", "int8")):
            base = "float32 plain"
        ref = base
        w = med(name)
        vs_main = med("main (transformers generate)") / w if not name.startswith("batch 1") else float("nan")
        print(
            f"{name:<30} {w:9.3f} {med(name, 'cpu'):7.2f} {60 / w:8.1f} {med(base) / w:8.2f} "
            f"{vs_main:7.2f} "
            f"{run['tokens']:7.1f} {run['same_text']:>4}/{run['n']:<3} vs {ref}"
        )
    if "int8 all" in runs:
        print(
            f"int8 all vs plain ({res['dtype']}): x{med('plain') / med('int8 all'):.2f}; vs main "
            f"x{med('main (transformers generate)') / med('int8 all'):.2f}"
        )
    if "accuracy_error" in res:
        print("accuracy not evaluated:", res["accuracy_error"])
    for k, a in res["accuracy"].items():
        lat = "n/a" if a["lc_lat4"] is None else f"{a['lc_lat4']:.3f} m"
        print(
            f"accuracy {k:<9} intention {a['acc']:.4f}, lane-change lateral RMSE at 4 s {lat}, "
            f"parse failures {a['parse_failures']}"
        )
    for k, d in res.get("drafts", {}).items():
        if d["proposed"]:
            print(f"drafts {k:<26} {d['accepted']}/{d['proposed']} draft tokens kept")
    print(
        f"peak RSS after plain {res['peak_rss_mb_after_plain']:.0f} MB, after every exact variant "
        f"{res['peak_rss_mb_after_exact']:.0f} MB"
    )
