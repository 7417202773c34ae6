"""Package data: the shipped LoRA adapters (one self-describing folder each), found by
`samllm.predictors.llm.default_adapter`."""
