"""samllm: interpretable lane-change prediction with language models (SAM-LLM).

Data flows one way: converters -> unified schema (samllm.schema, samllm.recording) -> samples ->
predictors -> replay -> evaluation.
"""

from pathlib import Path as _Path

# In a source checkout `converters/`, `cli/` and `schemas/` sit beside `samllm/` and are mapped to
# samllm.converters, samllm.cli and samllm.schemas by pyproject's package-dir. When Python finds this
# folder through the working directory (running from the repository root), the installed mapping is
# bypassed, so point the package's search path at the checkout root as well.
_root = _Path(__file__).resolve().parent.parent
if (_root / "pyproject.toml").is_file() and (_root / "converters" / "__init__.py").is_file():
    __path__.append(str(_root))  # noqa: F821 (module attribute of a package)

from samllm.errors import SamllmError, SchemaError, SourceError  # noqa: E402
from samllm.recording import Recording  # noqa: E402
from samllm.sources import load_recording, open_recordings  # noqa: E402
from samllm.version import __version__  # noqa: E402

__all__ = [
    "Recording",
    "SamllmError",
    "SchemaError",
    "SourceError",
    "__version__",
    "load_predictions",
    "load_recording",
    "open_recordings",
]


def __getattr__(name: str):
    # load_predictions reads results (the top of the data flow): imported on first use, so `import samllm`
    # does not load the predictors
    if name == "load_predictions":
        from samllm.results import load_predictions

        return load_predictions
    raise AttributeError(f"module 'samllm' has no attribute {name!r}")
