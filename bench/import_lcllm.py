"""Benchmark: `samllm import lcllm` on an LC-LLM-sized file (issue: real recordings / LC-LLM interchange).

Builds N scenes in LC-LLM's released format from a synthetic highD recording (samllm dataset rows exported
with samllm.prompts.lcllm.record_text, replicated to N), writes them as one JSON array, then measures wall
seconds of:
  1. the floor: json.load of the file (what any importer pays to read it);
  2. read_scenes: parsing every scene into sample fields;
  3. the whole import (parse, SAM fits of the lane changes, splits, prompt and answer texts, schema conform).
Prints scenes/s and the ratio of each step to the floor. LC-LLM's validation file has ~24,000 scenes.

Usage: python bench/import_lcllm.py [--scenes N]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from samllm.converters import highd
from samllm.converters.lcllm import read_scenes
from samllm.dataset import build_dataset, import_lcllm
from samllm.prompts.lcllm import record_text
from samllm.synthetic import write_synthetic_highd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=24000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        prefix = write_synthetic_highd(
            Path(tmp), num_vehicles=300, num_frames=9000, lane_change_share=0.5, seed=7
        )
        table, _ = build_dataset([highd.read_recording(highd.find_recordings(prefix)[0])])
        texts = [record_text(r) for r in table.to_pylist()]
        records = [{"text": texts[k % len(texts)]} for k in range(args.scenes)]
        path = Path(tmp) / "llama_val_bench.json"
        path.write_text(json.dumps(records, indent=4), encoding="utf-8")
        mb = path.stat().st_size / 1e6

        t0 = time.perf_counter()
        json.loads(path.read_text(encoding="utf-8"))
        floor = time.perf_counter() - t0
        t0 = time.perf_counter()
        scenes, _ = read_scenes(path, "bench")
        parse = time.perf_counter() - t0
        t0 = time.perf_counter()
        out, stats, _ = import_lcllm(path)
        whole = time.perf_counter() - t0
    n = args.scenes
    print(
        f"{n} scenes ({len(texts)} distinct, {mb:.1f} MB JSON); lane changes "
        f"{n - stats['by_intention']['keep']}"
    )
    print(f"json.load (floor)   {floor:7.2f} s  {n / floor:9.0f} scenes/s  1.00x")
    print(f"parse scenes        {parse:7.2f} s  {n / parse:9.0f} scenes/s  {parse / floor:.2f}x the floor")
    print(f"whole import        {whole:7.2f} s  {n / whole:9.0f} scenes/s  {whole / floor:.2f}x the floor")
    assert out.num_rows == n == len(scenes.rows)


if __name__ == "__main__":
    main()
