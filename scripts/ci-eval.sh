#!/usr/bin/env bash
# CI's batch evaluation: replay a small slice of the embedded sample with the shipped LLM adapter and the
# baselines, print the tables, and gate the LLM at thresholds the shipped adapter meets (exit 1 if it
# does not). Usage: scripts/ci-eval.sh OUTDIR [SAMPLES_PER_RECORDING] [GATES]
set -euo pipefail
out=${1:-ci-eval-out}
n=${2:-30}
gates=${3:-${SAMLLM_CI_GATES:-acc=0.9,parse=0.95,lat4=0.75,lon4_keep=1.2}}
bin=${SAMLLM:-samllm}
rm -rf "$out"
$bin convert sample "$out/converted" --to mcap
for mcap in "$out"/converted/*.mcap; do
  rid=$(basename "$mcap" .mcap)
  for p in llm cv ca; do
    $bin replay "$mcap" "$out/replay/${rid}_$p.mcap" --predictor "$p" --limit "$n"
  done
done
$bin evaluate "$out"/replay/*_llm.mcap "$out"/replay/*_cv.mcap "$out"/replay/*_ca.mcap --out "$out/eval" --no-plots
echo "== gate on the shipped adapter: $gates"
$bin evaluate "$out"/replay/*_llm.mcap --fail-under "$gates" --no-plots > "$out/eval/gate.md"
