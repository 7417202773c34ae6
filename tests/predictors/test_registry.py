"""Extension points: a new predictor is one module plus a registration, seen by the library and the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from samllm.errors import SamllmError
from samllm.predictors import Prediction, Predictor, get_predictor, names, register, unregister


class StandStill(Predictor):
    """A toy predictor: every vehicle keeps its lane and stops dead (x = y = 0)."""

    name = "still"

    def __init__(self, note: str = ""):
        self.note = note
        self.t = self.grid.traj_times()

    def predict(self, samples: list[dict]) -> list[Prediction]:
        return [
            Prediction(
                sample_id=str(r["sample_id"]),
                intention=0,
                probs=None,
                representation="points",
                sam_params=None,
                points=None,
                traj_t=self.t.copy(),
                traj_xy=np.zeros((len(self.t), 2)),
            )
            for r in samples
        ]


@pytest.fixture()
def still():
    register("still", StandStill)
    yield
    unregister("still")


def test_a_registered_predictor_is_built_by_name_with_its_options(still):
    assert names()[:4] == ("llm", "cv", "ca", "mlp") and "still" in names()
    p = get_predictor("still", note="x")
    assert isinstance(p, StandStill) and p.note == "x"
    with pytest.raises(SamllmError, match="already registered"):
        register("still", StandStill)
    with pytest.raises(SamllmError, match="unknown predictor 'nope'; choose one of llm, cv, ca, mlp, still"):
        get_predictor("nope")


def test_a_registered_predictor_replays_and_evaluates_like_a_built_in(still, synthetic_recording, tmp_path):
    from samllm.evaluate.metrics import evaluate
    from samllm.replay import replay
    from samllm.store import save_mcap

    src = save_mcap(synthetic_recording, tmp_path / "in.mcap", scene=False)
    res = replay(src, tmp_path / "out.mcap", get_predictor("still"), limit=20)
    report = evaluate(res.evalset())
    assert res.predictions == 20 and report["samples"] > 0
    # Standing still: the longitudinal error at 4 s is the distance driven, ~25-35 m/s * 4 s on a highway.
    assert report["classes"]["keep"]["lon_rmse_at"][-1] > 50


def test_the_cli_lists_registered_predictors(still):
    """The CLI's --predictor choices come from the registry (a plugin registered before the CLI loads)."""
    import importlib

    import samllm.cli.predict_cmd as predict_cmd
    import samllm.cli.replay_cmd as replay_cmd

    for mod in (predict_cmd, replay_cmd):
        importlib.reload(mod)
        cmd = next(v for v in vars(mod).values() if hasattr(v, "params") and hasattr(v, "callback"))
        opt = next(p for p in cmd.params if p.name in ("predictor", "predictor_name"))
        assert "still" in opt.type.choices
