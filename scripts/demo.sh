#!/usr/bin/env bash
# The main job on the embedded sample: convert -> dataset -> replay (shipped LLM adapter and baselines) ->
# evaluate, now one command (`samllm demo`, see `samllm demo --help`). Kept for old invocations.
# Usage: scripts/demo.sh OUTDIR [LIMIT]   (LIMIT: predict only N samples per recording; empty = all)
set -euo pipefail
out=${1:-demo-out}
limit=${2:-0}
exec "${SAMLLM:-samllm}" demo "$out" --limit "$limit"
