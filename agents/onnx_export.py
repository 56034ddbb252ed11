"""ONNX export of a policy file: the actor with its observation normalisation and action clipping.

The graph maps a batch of flat policy vectors (float32, ``[batch, obs_dim]``, the layout of
:func:`tasks.policy_vector`) to clipped actions ``[batch, act_dim]``, exactly what
:class:`agents.policy_file.Policy` computes, so a robot runtime needs nothing but the ONNX file.
The policy file's metadata and SHA-256 go into the model's metadata properties. Needs the
``onnx`` extra (``onnx``, ``onnxscript`` for torch's exporter, ``onnxruntime`` to check).
"""

from __future__ import annotations

import json
import logging
import os
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from safenav.agents.policy_file import Policy, load_policy, resolve_policy_path

INPUT, OUTPUT = "observation", "action"


class DeployableActor(nn.Module):
    """``clip(actor(clip((x - mean) * scale, ±c)), low, high)`` as one torch module."""

    def __init__(self, policy: Policy):
        super().__init__()
        self.actor = policy.actor
        scale = 1.0 / np.sqrt(np.asarray(policy.obs_var, dtype=np.float64) + policy.epsilon)
        self.register_buffer("mean", torch.as_tensor(np.asarray(policy.obs_mean), dtype=torch.float32))
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))
        self.register_buffer("low", torch.as_tensor(policy.low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(policy.high, dtype=torch.float32))
        self.clip_obs = float(policy.clip_obs)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """Clipped actions for a batch of flat observations."""
        z = torch.clamp((observation - self.mean) * self.scale, -self.clip_obs, self.clip_obs)
        return torch.minimum(torch.maximum(self.actor(z), self.low), self.high)


def _need(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise RuntimeError(f"ONNX export needs {module}: pip install 'safenav[onnx]'") from None


def export_onnx(policy_spec: str | Path, out: str | Path | None = None, opset: int = 18) -> Path:
    """Write the policy file's actor as a self-contained ONNX model (default: beside it, ``.onnx``).

    The model is checked by ``onnx.checker`` and, where onnxruntime is installed, against the
    policy file on 1,000 observations before it replaces ``out``.
    """
    onnx = _need("onnx")
    _need("onnxscript")  # torch's exporter
    source = resolve_policy_path(policy_spec)
    policy = load_policy(source)
    out = Path(out) if out is not None else source.with_suffix(".onnx")
    out.parent.mkdir(parents=True, exist_ok=True)
    # written beside, checked, and only then moved into place: a failed export leaves no .onnx behind
    partial = out.with_name(out.name + ".partial")
    try:
        _write(policy, partial, opset, onnx)
        try:
            import onnxruntime  # noqa: F401
        except ImportError:
            pass
        else:
            verify_export(partial, source)
        os.replace(partial, out)
    finally:
        partial.unlink(missing_ok=True)
    return out


def _write(policy: Policy, out: Path, opset: int, onnx) -> None:
    module = DeployableActor(policy).eval()
    example = torch.zeros(1, policy.obs_dim, dtype=torch.float32)
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)  # its notes on absent torchvision ops are noise here
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                module,
                (example,),
                str(out),
                input_names=[INPUT],
                output_names=[OUTPUT],
                opset_version=opset,
                dynamic_shapes={"observation": {0: torch.export.Dim("batch")}},
                external_data=False,
                dynamo=True,
                verbose=False,
            )
    finally:
        exporter_log.setLevel(level)
    model = onnx.load(str(out))
    props = {
        "safenav_policy_sha256": policy.sha256,
        "safenav_policy_metadata": json.dumps(policy.metadata, sort_keys=True),
        "safenav_observation_layout": json.dumps(policy.metadata.get("observation_layout")),
    }
    del model.metadata_props[:]
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.producer_name = "safenav"
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(out))


def onnx_actions(onnx_path: str | Path, observations: np.ndarray) -> np.ndarray:
    """Actions of an exported model for a batch of flat observations, run by onnxruntime."""
    ort = _need("onnxruntime")
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    return session.run([OUTPUT], {INPUT: np.asarray(observations, dtype=np.float32)})[0]


def max_onnx_difference(onnx_path: str | Path, policy_spec: str | Path, observations: np.ndarray) -> float:
    """Largest |onnxruntime action − policy-file action| over ``observations`` (rows)."""
    policy = load_policy(policy_spec)
    ours = np.stack([policy(row) for row in np.asarray(observations, dtype=np.float64)])
    return float(np.max(np.abs(onnx_actions(onnx_path, observations) - ours)))


def verify_export(onnx_path: str | Path, policy_spec: str | Path, n: int = 1000, seed: int = 0, tol: float = 1e-4):
    """Compare onnxruntime with the policy file on ``n`` observations spread over ±3σ of the
    training distribution (so clipping is exercised too); the max difference, or ValueError over ``tol``."""
    policy = load_policy(policy_spec)
    rng = np.random.default_rng(seed)
    std = np.sqrt(np.asarray(policy.obs_var, dtype=np.float64) + policy.epsilon)
    observations = policy.obs_mean + 3.0 * std * rng.standard_normal((n, policy.obs_dim))
    diff = max_onnx_difference(onnx_path, policy_spec, observations)
    if not diff <= tol:
        raise ValueError(f"{onnx_path}: onnxruntime differs from the policy file by {diff:.3g} (> {tol:g})")
    return diff
