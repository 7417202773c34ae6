"""Predictors behind one interface and one registry: `get_predictor(name, **opts)`.

A predictor has `.name`, `.describe() -> dict` and `.predict(samples: list[dict]) -> list[Prediction]`,
where samples are rows of the samples table. Built-in: "llm", "cv", "ca", "mlp"; a new predictor is one
module plus `register(name, factory)` (the CLI's `--predictor` choices read `names()`). Factories import
their module lazily, so torch is only imported by "llm" and "mlp".
"""

from __future__ import annotations

from collections.abc import Callable

from samllm.errors import SamllmError
from samllm.predictors.base import Prediction, Predictor

_REGISTRY: dict[str, Callable[..., Predictor]] = {}
#: Installed packages add predictors through this entry-point group (name = factory), loaded on first use.
ENTRY_POINT_GROUP = "samllm.predictors"
_plugins_loaded = False


def _load_plugins() -> None:
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            try:
                _REGISTRY[ep.name] = ep.load()
            except Exception as exc:  # a broken plugin must not take the built-in predictors down
                import warnings

                warnings.warn(
                    f"predictor plugin {ep.name!r} ({ep.value}) failed to load: {exc}", stacklevel=2
                )


def register(name: str, factory: Callable[..., Predictor], replace: bool = False) -> None:
    """Make `factory(**opts)` available as predictor `name` (to get_predictor and the CLI's --predictor).

    Raises:
        SamllmError: `name` is taken (unless `replace`).
    """
    if name in _REGISTRY and not replace:
        raise SamllmError(f"predictor {name!r} is already registered")
    _REGISTRY[name] = factory


def unregister(name: str) -> None:
    _REGISTRY.pop(name, None)


def names() -> tuple[str, ...]:
    """The registered predictor names, built-in ones first, then installed plugins."""
    _load_plugins()
    return tuple(_REGISTRY)


def get_predictor(name: str, **opts) -> Predictor:
    """Build a predictor by name; `opts` go to its constructor (see each class for options).

    Raises:
        SamllmError: unknown name or bad options.
    """
    _load_plugins()
    factory = _REGISTRY.get(name)
    if factory is None:
        raise SamllmError(f"unknown predictor {name!r}; choose one of {', '.join(_REGISTRY)}")
    return factory(**opts)


def _llm(**opts) -> Predictor:
    from samllm.predictors.llm import LLMPredictor

    return LLMPredictor(**opts)


def _kinematic(name: str, use_acceleration: bool) -> Callable[..., Predictor]:
    def build(**opts) -> Predictor:
        from samllm.predictors.kinematic import KinematicPredictor

        return KinematicPredictor(name, use_acceleration=use_acceleration, **opts)

    return build


def _mlp(**opts) -> Predictor:
    from samllm.predictors.mlp import MLPPredictor

    return MLPPredictor(**opts)


register("llm", _llm)
register("cv", _kinematic("cv", use_acceleration=False))
register("ca", _kinematic("ca", use_acceleration=True))
register("mlp", _mlp)

#: The built-in predictors (`names()` also lists registered ones).
NAMES = ("llm", "cv", "ca", "mlp")

__all__ = [
    "NAMES",
    "Prediction",
    "Predictor",
    "get_predictor",
    "names",
    "register",
    "unregister",
]
