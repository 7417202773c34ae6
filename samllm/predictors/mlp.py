"""A learned non-LLM baseline: a small torch MLP on the same numeric scene features the prompt shows.

It predicts the intention (3 classes) and the same hybrid trajectory representation as SAM-LLM: answer
points at 1-4 s for lane keeping, the 4 SAM parameters (W, D, v0, dvx) for lane changes. Training
targets come from the samples table's ground truth (points at the answer times, SAM parameters fitted
with samllm.sam when the table holds none). Features are chosen automatically as the numeric scalar
columns of the rows (identifiers, labels and ground truth excluded) plus the history positions;
missing values (an empty neighbour slot) are filled with the training mean and flagged by an indicator.
Training is full-batch Adam, seeded: seconds on a few thousand samples.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from samllm.errors import SamllmError
from samllm.predictors import targets as T
from samllm.predictors.base import Prediction, Predictor
from samllm.predictors.features import current_state, history_xy
from samllm.vocab import SAM_PARAMS

# Identifiers, labels, ground truth, map position (origin_*: where on the road, not how it drives) and the
# neighbour columns (added separately in slot order) are not features.
_EXCLUDE_PREFIXES = (
    "gt_",
    "sam_",
    "fit_",
    "ans",
    "prompt",
    "thought",
    "split",
    "sample_id",
    "recording_id",
    "agent_id",
    "intention",
    "kind",
    "t_ins",
    "t_ref",
    "frame",
    "source",
    "text",
    "lane_id",
    "nb_",
    "origin_",
    "carriageway",
    "yaw",
)
_CATEGORICAL = {"class": ("car", "truck"), "lane_position": ("leftmost", "middle", "rightmost", "only")}
_SLOT_FIELDS = ("vx", "dx", "dy", "gap")


def _slot_columns() -> list[str]:
    from samllm.samples.slots import SLOTS, slot_column

    return [slot_column(s, f) for s in SLOTS for f in _SLOT_FIELDS]


def select_features(rows: list[dict]) -> list[str]:
    """Numeric scalar columns present in the rows, in a stable order (sorted), plus neighbour slots; never a
    column the schema marks `"future"` (ground truth and what is made from it: `lc_offset_s`, null exactly
    for keep samples, was read as a feature and gave the label away)."""
    from samllm.schema import future_fields

    future = future_fields("samples")

    def numeric(v) -> bool:
        return v is None or (
            isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
        )

    names = {
        k
        for k in rows[0]
        if not k.startswith(_EXCLUDE_PREFIXES)
        and k not in future
        and all(numeric(r.get(k)) for r in rows)
        and any(r.get(k) is not None for r in rows)
    }
    try:
        slots = [c for c in _slot_columns() if c in rows[0]]
    except ImportError:
        slots = []
    return sorted(names) + slots


def feature_matrix(rows: list[dict], names: list[str], cats: dict) -> np.ndarray:
    """(n, f) float matrix with NaN for missing values; categorical columns one-hot; history appended."""
    cols = [np.array([np.nan if r.get(n) is None else float(r[n]) for r in rows]) for n in names]
    for cname, values in cats.items():
        for v in values:
            cols.append(np.array([1.0 if r.get(cname) == v else 0.0 for r in rows]))
    hist = [history_xy(r) for r in rows]
    if hist and all(h is not None for h in hist):
        cols.extend(np.array([h.ravel() for h in hist if h is not None]).T)
    return np.column_stack(cols) if cols else np.zeros((len(rows), 0))


class MLPPredictor(Predictor):
    """Args:
    model_path: a saved model (file written by `save`), or
    train_samples: rows (with ground truth) to fit on now;
    hidden, epochs, lr, weight_decay, seed: training settings;
    sam_model: the SAM variant the parameters refer to (default samllm.sam.DEFAULT_MODEL).
    """

    name = "mlp"

    def __init__(
        self,
        model_path: str | Path | None = None,
        train_samples: list[dict] | None = None,
        hidden: tuple[int, ...] = (128, 128),
        epochs: int = 600,
        lr: float = 3e-3,
        weight_decay: float = 1e-4,
        seed: int = 0,
        sam_model: str | None = None,
    ):
        from samllm import sam

        # Trained on answer points at the default grid's times (samllm.predictors.targets).
        self.trained_grid = self.grid
        self.t = self.grid.traj_times()
        self.cfg: dict[str, Any] = {
            "hidden": list(hidden),
            "epochs": epochs,
            "lr": lr,
            "weight_decay": weight_decay,
            "seed": seed,
            "sam_model": sam_model or sam.DEFAULT_MODEL,
        }
        self.model_path: Path | None = None
        if model_path is not None:
            self._load(Path(model_path))
        elif train_samples:
            self.fit(train_samples)
        else:
            raise SamllmError("the mlp predictor needs train_samples (rows with ground truth) or model_path")

    def _cv_points(self, vx: np.ndarray) -> np.ndarray:
        """(n, 4, 2) constant-speed positions (vx * t, 0) at the 4-point answer times of the trained grid
        (1, 2, 3, 4 s on the default grid): the points are learned as offsets from them."""
        t = (self.trained_grid or self.grid).answer_times(4)
        return np.stack([vx[:, None] * t[None, :], np.zeros((len(vx), len(t)))], axis=-1)

    # --- training -----------------------------------------------------------------------------------
    def fit(self, rows: list[dict]) -> dict:
        """Fit on rows carrying ground truth; returns training figures (loss, seconds, samples)."""
        import torch

        t0 = time.process_time()
        y_int = np.array([int(r["intention"]) for r in rows])
        pts = T.answer_points(rows)  # (n, 4, 2)
        sam_p = T.sam_params(rows, self.cfg["sam_model"])  # (n, 4), NaN for keep samples
        self.features = select_features(rows)
        self.cats = {k: list(v) for k, v in _CATEGORICAL.items() if k in rows[0]}
        x = feature_matrix(rows, self.features, self.cats)
        present = np.isfinite(x)
        # Columns never filled (no neighbour in that slot anywhere) get 0 rather than a NaN mean.
        self.mean = np.where(present, x, 0.0).sum(0) / np.maximum(present.sum(0), 1)
        self.has_nan = np.isnan(x).any(axis=0)
        xf = self._prep(x, fit=True)
        vx = np.array([current_state(r)[0] for r in rows])
        # Points are learned as offsets from constant speed along x, which removes the dominant term.
        res = pts - self._cv_points(vx)
        self.pt_mean, self.pt_std = (
            res.reshape(len(rows), -1).mean(0),
            res.reshape(len(rows), -1).std(0) + 1e-3,
        )
        lc = np.isfinite(sam_p).all(axis=1)
        if lc.any():
            self.sp_mean, self.sp_std = sam_p[lc].mean(0), sam_p[lc].std(0) + 1e-3
        else:
            self.sp_mean, self.sp_std = np.zeros(4), np.ones(4)
        torch.manual_seed(self.cfg["seed"])
        self.net = self._build(xf.shape[1])
        X = torch.tensor(xf, dtype=torch.float32)
        Yi = torch.tensor(y_int)
        Yp = torch.tensor((res.reshape(len(rows), -1) - self.pt_mean) / self.pt_std, dtype=torch.float32)
        Ys = torch.tensor(np.nan_to_num((sam_p - self.sp_mean) / self.sp_std), dtype=torch.float32)
        keep_m = torch.tensor(y_int == 0, dtype=torch.float32)
        lc_m = torch.tensor(lc, dtype=torch.float32)
        opt = torch.optim.Adam(
            self.net.parameters(), lr=self.cfg["lr"], weight_decay=self.cfg["weight_decay"]
        )
        ce = torch.nn.CrossEntropyLoss()
        for _ in range(self.cfg["epochs"]):
            out = self.net(X)
            loss = ce(out[:, :3], Yi)
            loss = loss + ((out[:, 3:11] - Yp) ** 2).mean(1).mul(keep_m).sum() / keep_m.sum().clamp(min=1)
            loss = loss + ((out[:, 11:15] - Ys) ** 2).mean(1).mul(lc_m).sum() / lc_m.sum().clamp(min=1)
            opt.zero_grad()
            loss.backward()
            opt.step()
        self.train_info = {
            "samples": len(rows),
            "final_loss": float(loss.detach()),
            "cpu_s": time.process_time() - t0,
            "features": len(self.features),
        }
        return self.train_info

    def _build(self, n_in: int):
        import torch

        layers, width = [], n_in
        for h in self.cfg["hidden"]:
            layers += [torch.nn.Linear(width, h), torch.nn.GELU()]
            width = h
        layers.append(torch.nn.Linear(width, 3 + 8 + 4))
        return torch.nn.Sequential(*layers)

    def _prep(self, x: np.ndarray, fit: bool = False) -> np.ndarray:
        ind = np.isnan(x[:, self.has_nan]).astype(float)
        x = np.where(np.isnan(x), self.mean, x)
        if fit:
            self.x_mean, self.x_std = x.mean(0), x.std(0) + 1e-6
        return np.hstack([(x - self.x_mean) / self.x_std, ind])

    # --- persistence ----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the model as one safetensors file (temp file, rename): the weights and the normalisation
        arrays as tensors, the settings and feature names as JSON in its metadata. No pickle: a shared model
        file cannot run code when loaded."""
        import torch
        from safetensors.torch import save_file

        from samllm.store.atomic import atomic_file

        path = Path(path)
        tensors = {f"net.{k}": v.detach().contiguous() for k, v in self.net.state_dict().items()}
        for k in _ARRAYS:
            tensors[f"arr.{k}"] = torch.from_numpy(np.ascontiguousarray(getattr(self, k), dtype=np.float64))
        info = {"cfg": self.cfg, "features": self.features, "cats": self.cats, "train_info": self.train_info}
        with atomic_file(path) as tmp:
            save_file(tensors, str(tmp), metadata={_META_KEY: json.dumps(info), "format": "samllm-mlp"})
        self.model_path = path
        return path

    def _load(self, path: Path) -> None:
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        if not path.is_file():
            raise SamllmError(f"{path}: mlp model file not found")
        try:
            from safetensors import safe_open

            with safe_open(str(path), framework="pt") as fh:
                meta = fh.metadata() or {}
            tensors = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise SamllmError(
                f"{path}: not a samllm MLP model (a safetensors file; pickled .pt files are refused, "
                f"they can run code): {exc}"
            ) from None
        if meta.get("format") != "samllm-mlp" or _META_KEY not in meta:
            raise SamllmError(f"{path}: not a samllm MLP model (no samllm-mlp metadata)")
        try:
            info = json.loads(meta[_META_KEY])
            self.cfg, self.features, self.cats, self.train_info = (
                info[k] for k in ("cfg", "features", "cats", "train_info")
            )
            for k in _ARRAYS:
                setattr(self, k, tensors[f"arr.{k}"].numpy())
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise SamllmError(f"{path}: damaged samllm MLP model ({exc!r})") from None
        self.has_nan = self.has_nan.astype(bool)
        n_in = len(self.x_mean) + int(np.sum(self.has_nan))
        self.net = self._build(n_in)
        try:
            self.net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
        except RuntimeError as exc:
            raise SamllmError(
                f"{path}: MLP weights do not match its settings: {str(exc).splitlines()[0]}"
            ) from None
        self.model_path = path

    # --- prediction -----------------------------------------------------------------------------------
    def describe(self) -> dict:
        return {
            "predictor": self.name,
            "model": str(self.model_path) if self.model_path else "trained in process",
            "adapter": None,
            "adapter_sha256": None,
            "format": "sam",
            "config": {**self.cfg, "features": self.features, "train": self.train_info},
        }

    def predict(self, samples: list[dict]) -> list[Prediction]:
        import torch

        from samllm import sam

        t0 = time.perf_counter()
        x = self._prep(feature_matrix(samples, self.features, self.cats))
        with torch.no_grad():
            out = self.net(torch.tensor(x, dtype=torch.float32)).numpy().astype(np.float64)
        probs = np.exp(out[:, :3] - out[:, :3].max(1, keepdims=True))
        probs /= probs.sum(1, keepdims=True)
        intent = probs.argmax(1)
        vx = np.array([current_state(r)[0] for r in samples])
        res = out[:, 3:11] * self.pt_std + self.pt_mean
        pts = res.reshape(-1, 4, 2) + self._cv_points(vx)
        sp = out[:, 11:15] * self.sp_std + self.sp_mean
        sp[:, 1] = np.clip(sp[:, 1], 0.5, None)  # D must stay positive
        sx, sy = sam.evaluate(self.cfg["sam_model"], sp, self.t, vx)
        per = (time.perf_counter() - t0) / max(1, len(samples))
        preds = []
        for i, row in enumerate(samples):
            if intent[i] == 0:
                xy = T.interpolate_points(pts[i], self.t)
                rep, params, points = "points", None, pts[i]
            else:
                xy = np.column_stack([sx[i], sy[i]])
                rep, points = "sam", None
                params = dict(zip(SAM_PARAMS, map(float, sp[i]), strict=True))
            preds.append(
                Prediction(
                    sample_id=str(row.get("sample_id", i)),
                    intention=int(intent[i]),
                    probs=probs[i].tolist(),
                    representation=rep,
                    sam_params=params,
                    points=points,
                    traj_t=self.t.copy(),
                    traj_xy=xy,
                    latency_s=per,
                )
            )
        return preds


_ARRAYS = ("mean", "has_nan", "x_mean", "x_std", "pt_mean", "pt_std", "sp_mean", "sp_std")
_META_KEY = "samllm_mlp"


def describe_json(p: MLPPredictor) -> str:
    return json.dumps(p.describe(), default=str)
