"""Training checkpoints that load without unpickling anything from the run folder.

SB3's own checkpoints (a zip whose ``data`` entry holds cloudpickled objects, and a pickled
``VecNormalize``) run code from the folder when loaded, so resuming a run folder received from
elsewhere would be as dangerous as unpickling a stranger's file. A checkpoint here is three
files, written in this order:

- ``checkpoint_<N>_steps.pt``: the model's state dicts (those SB3 saves, named by the
  algorithm's ``_get_torch_save_params``: policy, optimizers, PPOLag's cost critic and
  multiplier) and its counters, read back with ``torch.load(weights_only=True)``;
- ``checkpoint_<N>_steps.norm.npz``: the observation and return normalisation statistics as
  plain arrays (``allow_pickle=False``);
- ``checkpoint_<N>_steps.json``: the run's config and provenance; written last, it marks the
  checkpoint complete (a run killed mid-save resumes from the one before).

A resumed model is built afresh from the run's config and then given this state, so what a
checkpoint can contain is tensors, numbers and arrays, never code.
"""

from __future__ import annotations

import json
import os
import pickle
import re
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import VecNormalize

FORMAT = "safenav-checkpoint-1"
COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")
_NAME = re.compile(r"checkpoint_(\d+)_steps\.json$")


class CheckpointError(ValueError):
    """A checkpoint that is unreadable, holds something other than state, or does not fit the model."""


def _recursive_getattr(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def _replace(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def save_checkpoint(model, venv: VecNormalize, run_dir: Path, record: dict) -> Path:
    """Write the checkpoint of ``model`` and ``venv`` at its current step; the marker's path."""
    run_dir = Path(run_dir)
    steps = int(model.num_timesteps)
    stem = run_dir / f"checkpoint_{steps}_steps"
    _, variable_names = model._get_torch_save_params()
    state = {
        "format": FORMAT,
        "params": model.get_parameters(),
        "variables": {name: _recursive_getattr(model, name).detach().cpu().clone() for name in variable_names},
        "counters": {name: int(getattr(model, name)) for name in COUNTERS},
    }
    _replace(stem.with_suffix(".pt"), lambda p: torch.save(state, p))
    norm = {
        "obs_mean": venv.obs_rms.mean,
        "obs_var": venv.obs_rms.var,
        "obs_count": np.float64(venv.obs_rms.count),
        "ret_mean": np.asarray(venv.ret_rms.mean, dtype=np.float64),
        "ret_var": np.asarray(venv.ret_rms.var, dtype=np.float64),
        "ret_count": np.float64(venv.ret_rms.count),
        "returns": np.asarray(venv.returns, dtype=np.float64),
    }

    def write_norm(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez(f, **norm)

    _replace(run_dir / f"{stem.name}.norm.npz", write_norm)
    marker = stem.with_suffix(".json")
    _replace(marker, lambda p: p.write_text(json.dumps({**record, "format": FORMAT, "timesteps": steps}, indent=2)))
    return marker


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The marker (``checkpoint_<N>_steps.json``) of the newest complete checkpoint, or None.

    SB3-format checkpoints (``.zip`` and a pickled ``VecNormalize``) are refused: loading them
    would unpickle files from the folder.
    """
    run_dir = Path(run_dir)
    found = []
    for marker in run_dir.glob("checkpoint_*_steps.json"):
        match = _NAME.search(marker.name)
        stem = marker.with_suffix("")
        if match and stem.with_suffix(".pt").exists() and (run_dir / f"{stem.name}.norm.npz").exists():
            found.append((int(match.group(1)), marker))
    if found:
        return max(found)[1]
    legacy = sorted(run_dir.glob("checkpoint_*_steps.zip")) + sorted(run_dir.glob("checkpoint_vecnormalize_*.pkl"))
    if legacy:
        raise CheckpointError(
            f"{run_dir} holds checkpoints in SB3's pickled format ({legacy[0].name}, ...): they are not loaded, "
            "since unpickling them could run code from the folder; remove them to start the run afresh"
        )
    return None


def load_checkpoint(model, venv: VecNormalize, marker: Path) -> None:
    """Give a freshly built ``model`` and ``venv`` the state of the checkpoint ``marker`` names."""
    stem = Path(marker).with_suffix("")
    path = stem.with_suffix(".pt")
    try:
        state = torch.load(path, weights_only=True, map_location=get_device("cpu"))
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise CheckpointError(f"{path}: not a {FORMAT} file")
        model.set_parameters(state["params"], exact_match=True, device="cpu")
        for name, value in state["variables"].items():
            _recursive_getattr(model, name).data.copy_(value)
        for name in COUNTERS:
            setattr(model, name, int(state["counters"][name]))
    except CheckpointError:
        raise
    except pickle.UnpicklingError:
        raise CheckpointError(
            f"{path}: holds objects other than tensors and numbers; it is not read, since unpickling "
            "them could run code from the run folder"
        ) from None
    except Exception as err:  # truncated, missing keys, shapes of another architecture
        raise CheckpointError(f"{path}: not a usable checkpoint of this run ({type(err).__name__}: {err})") from None
    norm_path = stem.parent / f"{stem.name}.norm.npz"
    try:
        with np.load(norm_path, allow_pickle=False) as norm:
            arrays = {key: np.array(norm[key], dtype=np.float64) for key in norm.files}
        shapes_fit = arrays["obs_mean"].shape == venv.obs_rms.mean.shape == arrays["obs_var"].shape and arrays[
            "returns"
        ].shape == np.shape(venv.returns)
        if not shapes_fit or not all(np.all(np.isfinite(a)) for a in arrays.values()):
            raise ValueError("statistics of another shape, or not finite")
        if np.any(arrays["obs_var"] < 0) or arrays["ret_var"] < 0:
            raise ValueError("negative variance")
    except Exception as err:
        raise CheckpointError(
            f"{norm_path}: not usable normalisation statistics ({type(err).__name__}: {err})"
        ) from None
    venv.obs_rms.mean, venv.obs_rms.var = arrays["obs_mean"], arrays["obs_var"]
    venv.ret_rms.mean, venv.ret_rms.var = arrays["ret_mean"], arrays["ret_var"]
    venv.obs_rms.count, venv.ret_rms.count = float(arrays["obs_count"]), float(arrays["ret_count"])
    venv.returns = arrays["returns"]


class CheckpointCallback(BaseCallback):
    """Saves a checkpoint every ``save_freq`` calls (one call per vectorised step)."""

    def __init__(self, save_freq: int, run_dir: Path, record: dict):
        super().__init__()
        self.save_freq, self.run_dir, self.record = save_freq, Path(run_dir), record

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            save_checkpoint(self.model, self.model.get_vec_normalize_env(), self.run_dir, self.record)
        return True
