"""samllm's version, the one place it is written: read by pyproject (setuptools' dynamic version), re-exported
as `samllm.__version__`, and stamped into the files samllm writes (MCAP library field, replay metadata,
evaluation reports). A module of its own at the bottom, so writers low in the package read it without
importing the `samllm` package's facade (which imports the sources, converters and the store)."""

__version__ = "0.1.0"
