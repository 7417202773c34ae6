"""Package data: the unified schema (unified.json) and the third-party message schemas samllm writes."""
