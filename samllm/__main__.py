"""`python -m samllm ...`: the same command line as `samllm ...` (for environments without the script)."""

from samllm.cli.main import main

if __name__ == "__main__":
    main()
