"""Policy files: an actor's weights and metadata, loadable without running code from the file.

The file is a ``torch.save`` of plain tensors and strings, read back with
``torch.load(weights_only=True)`` (no pickle of arbitrary objects). Metadata (architecture,
observation layout and normalisation, action bounds, task, training config) is JSON inside it,
and a SHA-256 over metadata and tensors catches corruption (a flipped byte, a truncated file).
It is no signature: it sits in the same file, so whoever edits a file can write a matching one.
What a file says is therefore checked before anything is built from it (:func:`check_contents`:
a known activation, bounded dimensions, weights of the stated shapes, finite values). Each
failure is a :class:`PolicyFileError`, as is a file for another observation layout.
"""

from __future__ import annotations

import hashlib
import json
import math
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

FORMAT = "safenav-policy-1"
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}
# bounds on what a policy file may declare, checked before anything is built from it: far above
# any navigation policy (ours: 20 inputs, 2 x 64 hidden), far below what would exhaust memory
MAX_OBS_DIM, MAX_ACT_DIM, MAX_WIDTH, MAX_LAYERS = 4096, 64, 4096, 16


class PolicyFileError(ValueError):
    """A policy file that is unreadable, tampered with, or made for something else."""


def _digest(metadata: str, tensors: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256(metadata.encode())
    for name in sorted(tensors):
        h.update(name.encode())
        h.update(tensors[name].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def build_actor(obs_dim: int, act_dim: int, hidden: list[int], activation: str) -> nn.Sequential:
    """The MLP ``obs -> mean action`` (SB3's MlpPolicy actor: hidden layers, then a linear head)."""
    layers, last = [], obs_dim
    for width in hidden:
        layers += [nn.Linear(last, width), ACTIVATIONS[activation]()]
        last = width
    layers.append(nn.Linear(last, act_dim))
    return nn.Sequential(*layers)


@dataclass
class Policy:
    """A loaded deterministic actor: normalise the observation, forward, clip to the bounds."""

    actor: nn.Sequential
    metadata: dict
    obs_mean: np.ndarray
    obs_var: np.ndarray
    sha256: str = ""  # the file's checksum, to trace exports and results back to it

    def __post_init__(self):
        meta = self.metadata
        self.low = np.asarray(meta["action_low"], dtype=np.float64)
        self.high = np.asarray(meta["action_high"], dtype=np.float64)
        self.clip_obs = float(meta.get("clip_obs", 10.0))
        self.epsilon = float(meta.get("obs_epsilon", 1e-8))
        self.actor.eval()

    @property
    def obs_dim(self) -> int:
        """Length of the flat observation the actor reads."""
        return int(self.metadata["obs_dim"])

    def __call__(self, observation) -> np.ndarray:
        """``[v, omega]`` for a dict observation or the flat policy vector."""
        from safenav import tasks

        vec = tasks.policy_vector(observation) if isinstance(observation, dict) else np.asarray(observation, float)
        if vec.shape != (self.obs_dim,):
            raise ValueError(f"policy expects an observation of {self.obs_dim} values, got shape {vec.shape}")
        z = np.clip((vec - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs)
        with torch.no_grad():
            action = self.actor(torch.as_tensor(z, dtype=torch.float32)).numpy().astype(np.float64)
        return np.clip(action, self.low, self.high)


def save_policy(path: Path | str, actor: nn.Sequential, metadata: dict, obs_mean, obs_var) -> Path:
    """Write a policy file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {f"actor.{k}": v.detach().cpu().clone() for k, v in actor.state_dict().items()}
    tensors["obs_mean"] = torch.as_tensor(np.asarray(obs_mean, dtype=np.float64))
    tensors["obs_var"] = torch.as_tensor(np.asarray(obs_var, dtype=np.float64))
    meta = json.dumps({"format": FORMAT, **metadata}, sort_keys=True)
    torch.save({"metadata": meta, "tensors": tensors, "sha256": _digest(meta, tensors)}, path)
    return path


ZOO = Path(__file__).resolve().parent / "zoo"


def resolve_policy_path(spec: str | Path) -> Path:
    """A policy file path, or a zoo name ``zoo:robot/algo/seedN`` (``agents/zoo/robot/algo/seedN.pt``)."""
    text = str(spec)
    if text.startswith("zoo:"):
        path = ZOO / f"{text[4:]}.pt"
        if not path.is_file():
            shipped = sorted(str(p.relative_to(ZOO).with_suffix("")) for p in ZOO.rglob("*.pt"))
            raise PolicyFileError(f"no zoo policy {text!r}; the zoo has: {', '.join(shipped) or 'nothing yet'}")
        return path
    return Path(text).expanduser()


def _whole(value, low: int, high: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _fail(path: Path, field: str, allowed: str, value) -> None:
    shown = repr(value)
    raise PolicyFileError(f"{path}: {field} must be {allowed}, got {shown[:80]}")


def check_contents(path: Path, metadata: dict, tensors: dict[str, torch.Tensor]) -> None:
    """Refuse a policy file whose metadata or tensors do not describe a usable actor, before building it.

    The checksum only shows the file is as written (it sits in the file, so it proves nothing
    about who wrote it); this checks what was written: a known activation, dimensions and layer
    sizes within bounds, weights of exactly the stated shapes, finite values, non-negative
    variances, action bounds in order.
    """
    obs_dim, act_dim = metadata.get("obs_dim"), metadata.get("act_dim")
    hidden, activation = metadata.get("hidden"), metadata.get("activation")
    if not _whole(obs_dim, 1, MAX_OBS_DIM):
        _fail(path, "obs_dim", f"a whole number in [1, {MAX_OBS_DIM}]", obs_dim)
    if not _whole(act_dim, 1, MAX_ACT_DIM):
        _fail(path, "act_dim", f"a whole number in [1, {MAX_ACT_DIM}]", act_dim)
    if not (isinstance(hidden, list) and len(hidden) <= MAX_LAYERS and all(_whole(w, 1, MAX_WIDTH) for w in hidden)):
        _fail(path, "hidden", f"a list of at most {MAX_LAYERS} layer widths in [1, {MAX_WIDTH}]", hidden)
    if not isinstance(activation, str) or activation not in ACTIVATIONS:
        _fail(path, "activation", f"one of {', '.join(ACTIVATIONS)}", activation)
    for name in ("action_low", "action_high"):
        bound = metadata.get(name)
        if not (
            isinstance(bound, list)
            and len(bound) == act_dim
            and all(isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b) for b in bound)
        ):
            _fail(path, name, f"a list of act_dim = {act_dim} finite numbers", bound)
    if any(lo > hi for lo, hi in zip(metadata["action_low"], metadata["action_high"], strict=True)):
        _fail(path, "action_low", "at most action_high in every dimension", metadata["action_low"])
    for name, allowed in (("clip_obs", (0.0, math.inf)), ("obs_epsilon", (0.0, 1.0))):
        value = metadata.get(name, 1.0 if name == "clip_obs" else 0.0)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not (ok and (allowed[0] < value if name == "clip_obs" else allowed[0] <= value <= allowed[1])):
            _fail(path, name, "a positive finite number" if name == "clip_obs" else "a number in [0, 1]", value)
    expected = {"obs_mean": (obs_dim,), "obs_var": (obs_dim,)}
    widths = [obs_dim, *hidden, act_dim]
    for k in range(len(widths) - 1):  # nn.Sequential numbering: a Linear every second module
        expected[f"actor.{2 * k}.weight"] = (widths[k + 1], widths[k])
        expected[f"actor.{2 * k}.bias"] = (widths[k + 1],)
    if set(tensors) != set(expected):
        missing, extra = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
        raise PolicyFileError(
            f"{path}: tensors do not fit the stated architecture (missing {missing[:4]}, unexpected {extra[:4]})"
        )
    for name, shape in expected.items():
        tensor = tensors[name]
        if tuple(tensor.shape) != shape or not tensor.dtype.is_floating_point:
            _fail(path, f"tensor {name}", f"floating point of shape {shape}", f"{tensor.dtype} {tuple(tensor.shape)}")
        if not bool(torch.isfinite(tensor).all()):
            raise PolicyFileError(f"{path}: tensor {name} holds NaN or infinite values")
    if bool((tensors["obs_var"] < 0).any()):
        raise PolicyFileError(f"{path}: obs_var holds negative variances")


def load_policy(path: Path | str, expect_obs_dim: int | None = None) -> Policy:
    """Read and check a policy file (a path or ``zoo:`` name); PolicyFileError if it is unfit."""
    path = resolve_policy_path(path)
    if not path.is_file():
        raise PolicyFileError(f"{path}: no such policy file")
    try:
        blob = torch.load(path, weights_only=True, map_location="cpu")
        meta_text, tensors, digest = blob["metadata"], blob["tensors"], blob["sha256"]
        metadata = json.loads(meta_text)
    except pickle.UnpicklingError:  # torch's own text suggests weights_only=False: the unsafe way
        raise PolicyFileError(
            f"{path}: not a safenav policy file: it is corrupt or holds objects other than tensors, "
            "and unpickling those could run code from the file, so it is not read"
        ) from None
    except Exception as err:  # truncated zip, missing keys: all unreadable
        raise PolicyFileError(f"{path}: not a readable safenav policy file ({type(err).__name__}: {err})") from None
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        found = metadata.get("format") if isinstance(metadata, dict) else type(metadata).__name__
        raise PolicyFileError(f"{path}: format {found!r}, expected {FORMAT!r}")
    if not isinstance(tensors, dict) or not all(isinstance(v, torch.Tensor) for v in tensors.values()):
        raise PolicyFileError(f"{path}: its 'tensors' entry is not a dict of tensors")
    try:
        actual = _digest(meta_text, tensors)
    except (TypeError, RuntimeError) as err:  # tensors numpy cannot hold (bfloat16, sparse, ...)
        raise PolicyFileError(f"{path}: holds tensors of an unsupported kind ({err})") from None
    if actual != digest:
        raise PolicyFileError(f"{path}: checksum mismatch: the file was modified after it was written")
    check_contents(path, metadata, tensors)
    if expect_obs_dim is not None and int(metadata["obs_dim"]) != expect_obs_dim:
        raise PolicyFileError(
            f"{path}: made for {metadata['obs_dim']} observation values ({metadata.get('task')}), "
            f"this task gives {expect_obs_dim}"
        )
    actor = build_actor(
        int(metadata["obs_dim"]), int(metadata["act_dim"]), list(metadata["hidden"]), metadata["activation"]
    )
    state = {k[len("actor.") :]: v for k, v in tensors.items() if k.startswith("actor.")}
    try:
        actor.load_state_dict(state)
    except RuntimeError as err:
        raise PolicyFileError(f"{path}: weights do not fit the stated architecture: {err}") from None
    return Policy(actor, metadata, tensors["obs_mean"].numpy(), tensors["obs_var"].numpy(), digest)
