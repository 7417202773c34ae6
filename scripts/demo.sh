#!/usr/bin/env bash
# The main job on the embedded sample: convert -> dataset -> replay (shipped LLM adapter and baselines) ->
# evaluate. Usage: scripts/demo.sh OUTDIR [LIMIT]   (LIMIT: predict only the first N samples per recording)
set -euo pipefail
out=${1:-demo-out}
limit=${2:-}
bin=${SAMLLM:-samllm}
lim=()
[ -n "$limit" ] && lim=(--limit "$limit")

echo "== 1. convert the embedded sample (sample/) into the unified schema"
$bin convert sample "$out/converted"
for mcap in "$out"/converted/*.mcap; do $bin info "$mcap" --check; done

echo "== 2. prediction samples and training texts"
$bin dataset "$out/converted" "$out/dataset"

echo "== 3. replay every recording through the shipped LLM adapter and the baselines"
predictors=(llm cv ca)
for mcap in "$out"/converted/*.mcap; do
  rid=$(basename "$mcap" .mcap)
  for p in "${predictors[@]}"; do
    $bin replay "$mcap" "$out/replay/${rid}_$p.mcap" --predictor "$p" "${lim[@]}"
  done
done

echo "== 4. evaluate (the paper's tables, plots in $out/eval)"
files=()
for p in "${predictors[@]}"; do files+=("$out"/replay/*_"$p".mcap); done
$bin evaluate "${files[@]}" --out "$out/eval"
echo "done: annotated MCAPs in $out/replay/ (open them in Foxglove), report and plots in $out/eval/"
