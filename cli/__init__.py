"""The `samllm` command line: thin click commands that parse arguments, call the library and print."""
