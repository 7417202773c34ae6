"""Source converters: each turns one log format into a unified `Recording` (see samllm.converters.detect)."""
