"""Benchmark: the shipped adapter and the kinematic baselines on the real dev scenes, broken down by what the
scene looked like at its time (issue: lane changes seen before the lateral motion).

The scenes (`../shared/real-dev/scenes-dev.json`, DRIV-EX's release of real highD scenes) are read at run
time and never copied into the repository: everything this script writes goes under --out (git-ignored),
and only aggregate figures (counts, rates, RMSE, percentiles) are printed. They are for evaluation and
diagnosis only: no model or setting is chosen on them.

Steps, each reusing its output when it is already there (delete --out to redo):
  1. `samllm import lcllm` the scenes -> OUT/ds;
  2. `samllm predict` with cv, ca and the LLM (shipped adapter, or each --adapter) -> OUT/<name>.parquet;
  3. `samllm evaluate --by vy --by lane --by road --by class` -> OUT/report.md / report.json;
  4. the scenes' aggregate figures per class (samllm.samples.profile), beside those of each --corpus
     dataset (simulated samples), so the two can be compared.
Printed: Table 1 per predictor, the breakdowns, the profile table.

    python bench/real_dev.py [--scenes ../shared/real-dev/scenes-dev.json] [--out bench-out/real-dev]
        [--adapter adapters/smollm2-135m-sam_ca ...] [--keep-bias B] [--no-llm]
        [--corpus data/varied/ds-heldout ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENES = ROOT.parent / "shared" / "real-dev" / "scenes-dev.json"
BY = ("vy", "lane", "road", "class")


def samllm(*args: str) -> None:
    cmd = [sys.executable, "-m", "samllm", *args]
    print("+ samllm " + " ".join(args), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True, stdout=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=Path, default=DEFAULT_SCENES)
    ap.add_argument("--out", type=Path, default=ROOT / "bench-out" / "real-dev")
    ap.add_argument("--adapter", action="append", default=[], help="LLM adapter folder (default: shipped)")
    ap.add_argument("--no-llm", action="store_true", help="baselines only")
    ap.add_argument("--corpus", action="append", default=[], type=Path, help="simulated dataset to compare")
    ap.add_argument("--limit", type=int, default=None, help="first N scenes only (a quick look)")
    ap.add_argument("--keep-bias", type=float, default=0.0, help="the llm predictor's --keep-bias")
    args = ap.parse_args()
    if not args.scenes.is_file():
        sys.exit(f"{args.scenes}: not found (the real dev scenes live in ../shared/real-dev/)")
    out = args.out.resolve()
    inside = out == ROOT or ROOT in out.parents
    if inside and not (out == ROOT / "bench-out" or (ROOT / "bench-out") in out.parents):
        sys.exit(f"--out {out}: must lie outside the repository or under bench-out/ (git-ignored)")
    out.mkdir(parents=True, exist_ok=True)
    ds = out / "ds"
    if not (ds / "samples.parquet").is_file():
        samllm("import", "lcllm", str(args.scenes), str(ds), "--split", "test")
    limit = ["--limit", str(args.limit)] if args.limit else []
    baselines: list[Path] = []
    timing: dict[str, float] = {}
    for name in ("cv", "ca"):
        baselines.append(_predict(ds, out / f"{name}.parquet", ["-p", name, *limit], timing))
    llms: list[tuple[str, Path]] = []
    if not args.no_llm:
        for adapter in args.adapter or [None]:
            tag = "llm" if adapter is None else "llm-" + Path(adapter).name
            extra = [] if adapter is None else ["--adapter", adapter]
            if args.keep_bias:
                tag += f"-keep{args.keep_bias:+g}"
                extra += ["--keep-bias", str(args.keep_bias)]
            llms.append((tag, _predict(ds, out / f"{tag}.parquet", ["-p", "llm", *extra, *limit], timing)))
    by = [a for b in BY for a in ("--by", b)]
    # evaluate names a predictor by its kind, so each adapter is evaluated beside the baselines on its own
    for tag, preds in llms or [("baselines", None)]:
        dest = out if len(llms) <= 1 else out / tag
        files = [*baselines, *([preds] if preds else [])]
        samllm("evaluate", *map(str, files), "--against", str(ds), *by, "--out", str(dest), "--no-plots")
        if len(llms) > 1:
            print(f"\n# {tag}\n")
        print((dest / "report.md").read_text(encoding="utf-8"))
    import pyarrow.parquet as pq

    from samllm.samples.profile import markdown, scene_profile

    profiles = {f"real dev ({args.scenes.name})": scene_profile(pq.read_table(ds / "samples.parquet"))}
    for corpus in args.corpus:
        path = corpus / "samples.parquet" if corpus.is_dir() else corpus
        profiles[f"simulated ({corpus.name})"] = scene_profile(pq.read_table(path))
    print("\n## The scenes at their time, per class: median (p5 to p95)\n")
    print(markdown(profiles))
    (out / "profile.json").write_text(json.dumps(profiles, indent=2) + "\n", encoding="utf-8")
    print(f"\nprediction wall time (s): {json.dumps(timing)}")


def _predict(ds: Path, dest: Path, args: list[str], timing: dict[str, float]) -> Path:
    if not dest.is_file():
        t0 = time.perf_counter()
        samllm("predict", str(ds), "--split", "all", "-o", str(dest), *args)
        timing[dest.stem] = round(time.perf_counter() - t0, 1)
    return dest


if __name__ == "__main__":
    main()
