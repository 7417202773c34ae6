"""Predictors behind one interface: `get_predictor(name, **opts)` for "llm", "cv", "ca", "mlp".

A predictor has `.name`, `.describe() -> dict` and `.predict(samples: list[dict]) -> list[Prediction]`,
where samples are rows of the samples table. torch is only imported by "llm" and "mlp".
"""

from __future__ import annotations

from samllm.errors import SamllmError
from samllm.predictors.base import HORIZON_S, STEP_S, Prediction, Predictor, traj_times

NAMES = ("llm", "cv", "ca", "mlp")


def get_predictor(name: str, **opts) -> Predictor:
    """Build a predictor by name; `opts` go to its constructor (see each class for options).

    Raises:
        SamllmError: unknown name or bad options.
    """
    if name == "cv":
        from samllm.predictors.kinematic import KinematicPredictor

        return KinematicPredictor("cv", use_acceleration=False, **opts)
    if name == "ca":
        from samllm.predictors.kinematic import KinematicPredictor

        return KinematicPredictor("ca", use_acceleration=True, **opts)
    if name == "llm":
        from samllm.predictors.llm import LLMPredictor

        return LLMPredictor(**opts)
    if name == "mlp":
        from samllm.predictors.mlp import MLPPredictor

        return MLPPredictor(**opts)
    raise SamllmError(f"unknown predictor {name!r}; choose one of {', '.join(NAMES)}")


__all__ = ["HORIZON_S", "NAMES", "STEP_S", "Prediction", "Predictor", "get_predictor", "traj_times"]
