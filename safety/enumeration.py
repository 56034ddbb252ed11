"""Probabilistic enumeration of a policy's unsafe input regions (ε-ProVe style), batched by level.

A :class:`Property` is an input box and an output condition: the action is *unsafe* where
every row of ``A a > b`` holds, i.e. where ``g(x) = min_j (A N(x) − b)_j > 0``. The
enumeration splits the box breadth first. Each frontier box is first bounded soundly by
interval propagation (IBP): ``g > 0`` on all of it marks it unsafe with certainty, ``g ≤ 0``
on all of it drops it. The rest get ``n`` uniform samples: all unsafe → accepted, with
Wilks' order-statistics guarantee that with probability ≥ 1 − Rⁿ at least a fraction R of it
is unsafe; unsafe fraction below ``p_min`` → dropped as safe; otherwise it is split in two
(rule "distr": cut where the unsafe samples stop short of the box, else along the side where
unsafe and safe samples differ most, at the unsafe samples' median) and goes on, up to
``max_depth``. Boxes still open when the depth, box or time budget runs out are reported as
*undecided* with their sampled unsafe fraction, so a conservative user can treat them as unsafe
too (docs/design.md, "Probabilistic enumeration"). Enumerating the unsafe set this way
under-approximates it (a box under ``p_min`` unsafe at the root is dropped whole); the
*conservative reading* (``EnumerationConfig(reading="conservative")``) enumerates the safe set
as well — a box counts as safe only when interval bounds prove it or every sample is safe —
and reads the unsafe set as its complement: the accepted unsafe boxes and the undecided ones.

Each level is one batched forward pass (in chunks), not one box at a time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from threadpoolctl import ThreadpoolController
from torch import nn

from safenav.safety import _enumeration


def _identity(x):
    return x


def _relu(x):
    return np.maximum(x, 0.0)


ACTIVATIONS = {nn.Tanh: np.tanh, nn.ReLU: _relu, nn.Identity: _identity}
TORCH_ACTIVATIONS = {np.tanh: torch.tanh, _relu: torch.relu, _identity: _identity}
KERNEL_ACTIVATIONS = {_identity: 0, np.tanh: 1, _relu: 2}  # safety/_enumeration.c's codes
KERNEL_MAX_LAYERS = 16  # its MAX_LAYERS


@dataclass
class Network:
    """A feed-forward policy as the enumeration sees it: input normalisation, MLP, action clip.

    ``action = clip(mlp(clip((x − mean) · scale, ±clip_obs)), low, high)``; the MLP is Linear
    layers with Tanh/ReLU/Identity between them. Samples are evaluated in float32 (as the
    deployed policy is, and 3× faster here than float64); interval bounds in float64.
    """

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    activations: list  # after each Linear but the last
    mean: np.ndarray
    scale: np.ndarray
    clip_obs: float = math.inf
    low: np.ndarray | None = None
    high: np.ndarray | None = None

    @classmethod
    def from_sequential(
        cls, mlp: nn.Sequential, mean=None, scale=None, clip_obs=math.inf, low=None, high=None
    ) -> Network:
        """Read an ``nn.Sequential`` of Linear and Tanh/ReLU/Identity layers."""
        weights, biases, acts = [], [], []
        for layer in mlp:
            if isinstance(layer, nn.Linear):
                if len(weights) > len(acts):
                    acts.append(ACTIVATIONS[nn.Identity])
                weights.append(layer.weight.detach().double().numpy().copy())
                biases.append(layer.bias.detach().double().numpy().copy())
            elif type(layer) in ACTIVATIONS and weights and len(acts) < len(weights):
                acts.append(ACTIVATIONS[type(layer)])
            else:
                raise ValueError(f"cannot enumerate through {layer!r}: Linear layers with Tanh/ReLU between them only")
        if not weights:
            raise ValueError("the network has no Linear layer")
        if len(acts) == len(weights):
            raise ValueError("the network ends with an activation; the enumeration expects a Linear output layer")
        d = weights[0].shape[1]
        mean = np.zeros(d) if mean is None else np.asarray(mean, dtype=np.float64)
        scale = np.ones(d) if scale is None else np.asarray(scale, dtype=np.float64)
        if mean.shape != (d,) or scale.shape != (d,) or np.any(scale <= 0):
            raise ValueError(f"mean and scale must be ({d},), scale > 0")
        low = None if low is None else np.asarray(low, dtype=np.float64)
        high = None if high is None else np.asarray(high, dtype=np.float64)
        return cls(weights, biases, acts, mean, scale, float(clip_obs), low, high)

    @classmethod
    def from_policy(cls, policy) -> Network:
        """From a loaded policy file (:class:`agents.policy_file.Policy`, read by its attributes)."""
        scale = 1.0 / np.sqrt(np.asarray(policy.obs_var, dtype=np.float64) + policy.epsilon)
        return cls.from_sequential(policy.actor, policy.obs_mean, scale, policy.clip_obs, policy.low, policy.high)

    @property
    def input_dim(self) -> int:
        """Length of the input vector."""
        return self.weights[0].shape[1]

    @property
    def output_dim(self) -> int:
        """Length of the action."""
        return self.weights[-1].shape[0]

    def __post_init__(self):
        self._torch = [
            (torch.as_tensor(w, dtype=torch.float32), torch.as_tensor(b, dtype=torch.float32))
            for w, b in zip(self.weights, self.biases, strict=True)
        ]
        self._torch_acts = [TORCH_ACTIVATIONS[f] for f in self.activations]
        self._mean32 = torch.as_tensor(self.mean, dtype=torch.float32)
        self._scale32 = torch.as_tensor(self.scale, dtype=torch.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Actions for a batch of inputs ``(k, d)``, in float32 like the deployed policy."""
        x = torch.as_tensor(np.asarray(x, dtype=np.float32))
        with torch.no_grad():
            z = torch.clamp((x - self._mean32) * self._scale32, -self.clip_obs, self.clip_obs)
            for i, (w, b) in enumerate(self._torch):
                z = torch.addmm(b, z, w.T)
                if i < len(self._torch_acts):
                    z = self._torch_acts[i](z)
        return self._clip_action(z.numpy().astype(np.float64))

    def kernel_args(self, prop: Property) -> tuple[bytes, bytes, bytes]:
        """The network and ``prop``'s condition packed for safety/_enumeration.c."""
        if len(self.weights) > KERNEL_MAX_LAYERS:
            raise ValueError(
                f"the compiled sampling takes at most {KERNEL_MAX_LAYERS} Linear layers, the network has "
                f"{len(self.weights)}: enumerate it with EnumerationConfig(compiled=False)"
            )
        widths = [self.input_dim] + [w.shape[0] for w in self.weights]
        codes = [KERNEL_ACTIVATIONS[f] for f in self.activations]
        dims = np.array([self.input_dim, len(self.weights), len(prop.b), *widths, *codes], dtype=np.int32)
        out = self.output_dim
        parts = [self.mean, self.scale, [min(self.clip_obs, float(np.finfo(np.float32).max))]]
        for w, b in zip(self.weights, self.biases, strict=True):
            parts += [w.ravel(), b]
        parts += [
            np.full(out, -np.inf) if self.low is None else self.low,
            np.full(out, np.inf) if self.high is None else self.high,
        ]
        params = np.concatenate([np.asarray(p, dtype=np.float64).ravel() for p in parts]).astype(np.float32)
        cond = np.concatenate([prop.A.ravel(), prop.b]).astype(np.float64)
        return dims.tobytes(), params.tobytes(), cond.tobytes()

    def _clip_action(self, a):
        if self.low is not None:
            a = np.maximum(a, self.low)
        if self.high is not None:
            a = np.minimum(a, self.high)
        return a

    def bounds(self, lows: np.ndarray, highs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sound interval bounds of the actions over boxes ``[lows, highs]`` (each ``(k, d)``)."""
        lo = np.clip((lows - self.mean) * self.scale, -self.clip_obs, self.clip_obs)
        hi = np.clip((highs - self.mean) * self.scale, -self.clip_obs, self.clip_obs)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            mid, rad = (lo + hi) / 2, (hi - lo) / 2
            centre, spread = mid @ w.T + b, rad @ np.abs(w).T
            lo, hi = centre - spread, centre + spread
            if i < len(self.activations):  # monotone activations map bounds to bounds
                lo, hi = self.activations[i](lo), self.activations[i](hi)
        return self._clip_action(lo), self._clip_action(hi)


@dataclass
class Property:
    """An input box ``[low, high]`` and the unsafe-output condition ``A a > b`` (all rows)."""

    low: np.ndarray
    high: np.ndarray
    A: np.ndarray
    b: np.ndarray
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.low, self.high = np.asarray(self.low, np.float64), np.asarray(self.high, np.float64)
        self.A, self.b = np.atleast_2d(np.asarray(self.A, np.float64)), np.atleast_1d(np.asarray(self.b, np.float64))
        if self.low.shape != self.high.shape or self.low.ndim != 1:
            raise ValueError("low and high must be vectors of one length")
        if not (np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high)) and np.all(self.low <= self.high)):
            raise ValueError(f"property {self.name!r}: the input box must be finite with low <= high")
        if self.A.shape[0] != self.b.shape[0] or not np.all(np.isfinite(self.A)) or not np.all(np.isfinite(self.b)):
            raise ValueError(f"property {self.name!r}: A (m, act_dim) and b (m,) must be finite and match")

    def margin(self, actions: np.ndarray) -> np.ndarray:
        """``g = min_j (A a − b)_j`` per action row; > 0 where the action is unsafe."""
        return np.min(actions @ self.A.T - self.b, axis=-1)

    def margin_bounds(self, a_lo: np.ndarray, a_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interval bounds of ``g`` for actions within ``[a_lo, a_hi]``."""
        pos, neg = np.maximum(self.A, 0), np.minimum(self.A, 0)
        row_lo = a_lo @ pos.T + a_hi @ neg.T - self.b
        row_hi = a_hi @ pos.T + a_lo @ neg.T - self.b
        return row_lo.min(axis=-1), row_hi.min(axis=-1)


READINGS = ("unsafe", "conservative")


@dataclass(frozen=True)
class EnumerationConfig:
    """ε-ProVe's parameters (paper defaults) and this implementation's budgets."""

    R: float = 0.995
    samples: int = 3500
    p_min: float = 0.01
    max_depth: int = 18
    interval_bounds: bool = True
    screen: int = 500  # samples that first decide if a box can still be accepted (0: all, as ε-ProVe)
    max_boxes: int = 200_000  # boxes examined in all, a budget
    time_budget: float | None = None  # seconds
    chunk: int = 1 << 13  # samples per forward pass (small passes stay in cache: faster here than big ones)
    seed: int = 0
    max_undecided: float = 0.05  # a result leaving more of the box undecided is inconclusive
    # "unsafe": enumerate the unsafe set (ε-ProVe): boxes sampled under p_min unsafe are dropped as
    # safe, an under-approximation. "conservative": enumerate the safe set too: a box is safe only
    # when interval bounds prove it or all its samples are safe (the same Wilks guarantee, for
    # safety), nothing is dropped on a low fraction, and the unsafe set is what is not shown safe
    # (the accepted unsafe boxes and the undecided ones)
    reading: str = "unsafe"
    # draw and evaluate the samples in C (safety/_enumeration.c: float32, an approximate tanh
    # within 4e-7) and stop a box's acceptance draw at its first dissenting sample; False: numpy
    # draws, the torch network, every sample drawn (the reference the tests hold the kernel to)
    compiled: bool = True
    # compiled only: a child's screen starts with the fresh screen points of its last ``inherit``
    # ancestors (parent, grandparent, ...) that lie in it (at most half of it; the rest drawn
    # fresh): fewer samples per box, the same split statistics (acceptance still counts n fresh
    # samples, and fractions only the fresh ones); 0: none
    inherit: int = 2

    def __post_init__(self):
        if self.reading not in READINGS:
            raise ValueError(f"reading must be one of {', '.join(READINGS)}, got {self.reading!r}")
        if not 0 < self.R < 1 or self.samples < 1 or not 0 <= self.p_min < 1 or self.max_depth < 0:
            raise ValueError("need 0 < R < 1, samples >= 1, 0 <= p_min < 1, max_depth >= 0")
        if self.screen < 0 or self.chunk < 1:
            raise ValueError("need screen >= 0 and chunk >= 1")
        if isinstance(self.inherit, bool) or not isinstance(self.inherit, int) or self.inherit < 0:
            raise ValueError(f"inherit must be a whole number of generations >= 0, got {self.inherit!r}")
        if not 0 <= self.max_undecided <= 1:
            raise ValueError(f"max_undecided must be in [0, 1], got {self.max_undecided}")

    @property
    def per_box_delta(self) -> float:
        """``Rⁿ``: the chance that a box less than R unsafe passes all ``n`` samples."""
        return self.R**self.samples


@dataclass
class EnumerationResult:
    """Unsafe boxes (sampled or proven), undecided ones, and what the guarantee is."""

    prop: Property
    config: EnumerationConfig
    unsafe_low: np.ndarray  # (k, d)
    unsafe_high: np.ndarray
    proven: np.ndarray  # (k,) bool: unsafe on all of the box, by interval bounds
    undecided_low: np.ndarray
    undecided_high: np.ndarray
    undecided_fraction: np.ndarray  # sampled unsafe fraction of each undecided box
    boxes_examined: int
    levels: int
    seconds: float
    stopped_by: str  # "done", "max_boxes" or "time_budget" (depth limits make undecided boxes, not a stop)
    # boxes shown safe (the conservative reading only: proven, or all samples safe)
    safe_low: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    safe_high: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def _volume(self, lows, highs) -> float:
        width = self.prop.high - self.prop.low
        free = width > 0
        if len(lows) == 0:
            return 0.0
        return float(np.sum(np.prod((highs[:, free] - lows[:, free]) / width[free], axis=1)))

    @property
    def unsafe_fraction(self) -> float:
        """Volume of the unsafe boxes over the property's box (free dimensions): a lower estimate."""
        return self._volume(self.unsafe_low, self.unsafe_high)

    @property
    def undecided_volume(self) -> float:
        """Volume fraction left undecided."""
        return self._volume(self.undecided_low, self.undecided_high)

    @property
    def safe_fraction(self) -> float:
        """Volume shown safe (the conservative reading; 0 in the unsafe reading, which does not
        enumerate the safe set)."""
        return self._volume(self.safe_low, self.safe_high)

    @property
    def conclusive(self) -> bool:
        """Whether at most ``config.max_undecided`` of the box is left undecided.

        An inconclusive result bounds the unsafe fraction only between :attr:`unsafe_fraction`
        and :attr:`unsafe_fraction_upper`: a "fraction 0" with most of the box undecided says
        nothing about the box, and :meth:`summary` says so.
        """
        return self.undecided_volume <= self.config.max_undecided

    @property
    def unsafe_fraction_upper(self) -> float:
        """The unsafe fraction if every undecided box were wholly unsafe."""
        return self.unsafe_fraction + self.undecided_volume

    @property
    def confidence(self) -> float:
        """Probability (union bound) that every sampled unsafe box is at least R unsafe.

        It speaks of the accepted boxes only; with no box accepted it is 1 trivially, which is
        why an inconclusive result is flagged (:attr:`conclusive`)."""
        k = int(np.sum(~self.proven))
        return max(0.0, 1.0 - k * self.config.per_box_delta)

    def summary(self) -> dict:
        """The figures of the result as plain JSON-able values."""
        return {
            "property": self.prop.name,
            "unsafe_boxes": len(self.unsafe_low),
            "proven_boxes": int(np.sum(self.proven)),
            "unsafe_fraction": self.unsafe_fraction,
            "unsafe_fraction_upper": self.unsafe_fraction_upper,
            "conclusive": self.conclusive,
            "undecided_boxes": len(self.undecided_low),
            "undecided_fraction": self.undecided_volume,
            "reading": self.config.reading,
            "safe_fraction": self.safe_fraction,
            "confidence": self.confidence,
            "R": self.config.R,
            "boxes_examined": self.boxes_examined,
            "levels": self.levels,
            "seconds": self.seconds,
            "stopped_by": self.stopped_by,
        }


def _split(lows, highs, points, unsafe):
    """Two children per box by the "distr" rule, from each box's samples and their labels."""
    k, n, d = points.shape
    width = highs - lows
    inverse = 1.0 / np.where(width > 0, width, 1.0)  # (a product, as the C split computes it)
    u = (points - lows[:, None, :]) * inverse[:, None, :]
    mask = unsafe[:, :, None]
    umin = np.where(mask, u, np.inf).min(axis=1)  # boxes that get here have an unsafe sample
    umax = np.where(mask, u, -np.inf).max(axis=1)
    free = width > 0
    gap_hi = np.where(free, 1.0 - umax, -1.0)  # empty room above the unsafe samples
    gap_lo = np.where(free, umin, -1.0)
    gap = np.maximum(gap_hi, gap_lo)
    dim_gap = np.argmax(gap, axis=1)
    rows = np.arange(k)
    use_gap = gap[rows, dim_gap] > 0.1  # the unsafe samples' max < 0.9 or min > 0.1
    cut_u = np.where(gap_hi[rows, dim_gap] >= gap_lo[rows, dim_gap], umax[rows, dim_gap], umin[rows, dim_gap])
    # otherwise: the side along which the unsafe and the safe samples differ most (their means,
    # in the box's own units), cut at the unsafe samples' median. Where no side separates them,
    # the widest side in absolute units. (A side chosen by width relative to the property's box
    # cycles through every input in index order: in 23 dimensions the one that matters is split
    # once every 23 levels, and a depth budget runs out before anything is decided.)
    count_unsafe = unsafe.sum(axis=1)
    n_unsafe = np.maximum(count_unsafe, 1)[:, None]
    n_safe = np.maximum(n - count_unsafe, 1)[:, None]
    sum_unsafe = np.matmul(unsafe.astype(u.dtype)[:, None, :], u)[:, 0, :]  # one pass, no masked copies
    mean_unsafe = sum_unsafe / n_unsafe
    mean_safe = (u.sum(axis=1) - sum_unsafe) / n_safe
    separation = np.where(free, np.abs(mean_unsafe - mean_safe), -1.0)
    dim_sep = np.argmax(separation, axis=1)
    dim_abs = np.argmax(np.where(free, width, -1.0), axis=1)
    # a separation this small is what sampling noise gives (~3 standard errors of a mean of n/2)
    noise = 3.0 * np.sqrt(1.0 / 12.0) * np.sqrt(1.0 / n_unsafe[:, 0] + 1.0 / n_safe[:, 0])
    dim_wide = np.where(separation[rows, dim_sep] > noise, dim_sep, dim_abs)
    along = np.sort(np.where(unsafe, u[rows, :, dim_wide], np.inf), axis=1)
    count = unsafe.sum(axis=1)
    median = (along[rows, (count - 1) // 2] + along[rows, count // 2]) / 2
    median = np.clip(median, 0.05, 0.95)  # never a sliver
    dim = np.where(use_gap, dim_gap, dim_wide)
    cut = np.where(use_gap, cut_u, median)
    # no unsafe sample among those given (the conservative reading splits boxes whose unsafe
    # points only its later samples met): halve the widest side
    blind = count_unsafe == 0
    dim, cut = np.where(blind, dim_abs, dim), np.where(blind, 0.5, cut)
    at = lows[rows, dim] + cut * width[rows, dim]
    left_high, right_low = highs.copy(), lows.copy()
    left_high[rows, dim] = at
    right_low[rows, dim] = at
    return np.concatenate([lows, right_low]), np.concatenate([left_high, highs])


@dataclass
class _Parents:
    """Per frontier box, what its parent's screen left it: the parent's box and seed, how many of
    its screen points were drawn fresh from that seed after how many inherited ones, and its
    screen's labels (``flags[offset : offset + fresh]`` are the fresh points', in the order the
    seed draws them)."""

    low: np.ndarray  # (k, d)
    high: np.ndarray
    seed: np.ndarray  # (k,) uint64
    fresh: np.ndarray  # (k,) int64; 0: nothing to inherit
    offset: np.ndarray  # (k,) int64
    flags: np.ndarray  # (k, m) uint8

    FIELDS = ("low", "high", "seed", "fresh", "offset", "flags")

    @classmethod
    def none(cls, k: int, d: int, m: int) -> _Parents:
        """Boxes with nothing to inherit."""
        zeros = np.zeros(k, np.int64)
        return cls(np.zeros((k, d)), np.zeros((k, d)), np.zeros(k, np.uint64), zeros, zeros, np.zeros((k, m), np.uint8))

    def take(self, which) -> _Parents:
        """The rows ``which`` (a mask, indices or a slice)."""
        return _Parents(*(getattr(self, f)[which] for f in self.FIELDS))

    def twice(self) -> _Parents:
        """Each row for both children of a split, in the order the split returns them."""
        return _Parents.join([self, self])

    @staticmethod
    def join(parts: list[_Parents]) -> _Parents:
        """Rows of several, in order."""
        return _Parents(*(np.concatenate([getattr(p, f) for p in parts]) for f in _Parents.FIELDS))

    def arrays(self) -> tuple:
        """The C-contiguous arrays safety/_enumeration.c's ``inherit`` reads."""
        return tuple(np.ascontiguousarray(getattr(self, f)) for f in self.FIELDS)


def _seeds(rng: np.random.Generator, k: int) -> np.ndarray:
    """One seed per box for the compiled draws, from the enumeration's own generator (so its seed
    decides everything, and a box's points can be drawn again from its seed)."""
    return rng.integers(0, 1 << 63, size=k, dtype=np.uint64)


def _split_compiled(lows, highs, points, unsafe, rows=None):
    """:func:`_split` in C (safety/_enumeration.c), the same rule in the same arithmetic order;
    ``rows``: split only those boxes (indices), reading the arrays in place."""
    k, d = lows.shape
    rows = np.arange(k, dtype=np.int64) if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
    out_lo, out_hi = np.empty((2 * len(rows), d)), np.empty((2 * len(rows), d))
    _enumeration.split(
        d,
        np.ascontiguousarray(lows, dtype=np.float64),
        np.ascontiguousarray(highs, dtype=np.float64),
        np.ascontiguousarray(points, dtype=np.float32),
        np.ascontiguousarray(unsafe, dtype=bool),
        rows,
        out_lo,
        out_hi,
    )
    return out_lo, out_hi


_THREADPOOLS: ThreadpoolController | None = None


def _one_blas_thread():
    """numpy's BLAS held to one thread while an enumeration runs (a context manager).

    The enumeration runs in one thread (parallel work goes to processes, one per core: `safenav
    enumerate --workers`); the interval bounds' products would otherwise wake OpenBLAS's other
    threads, which then spin beside the compiled sampling, on a 2-core machine here 10 % of its
    speed (0.17 against 0.157 ms a box, benchmarks/enumeration_bench.py's workload).
    """
    global _THREADPOOLS
    if _THREADPOOLS is None:
        _THREADPOOLS = ThreadpoolController()
    return _THREADPOOLS.limit(limits=1, user_api="blas")


def enumerate_unsafe(network: Network, prop: Property, config: EnumerationConfig | None = None) -> EnumerationResult:
    """Enumerate the regions of ``prop``'s box where ``network``'s action is unsafe."""
    with _one_blas_thread():
        return _enumerate(network, prop, config)


def _enumerate(network: Network, prop: Property, config: EnumerationConfig | None) -> EnumerationResult:
    config = config or EnumerationConfig()
    d = network.input_dim
    if prop.low.shape != (d,):
        raise ValueError(f"property {prop.name!r} has {prop.low.size} inputs, the network takes {d}")
    if prop.A.shape[1] != network.output_dim:
        raise ValueError(
            f"property {prop.name!r} constrains {prop.A.shape[1]} outputs, the network has {network.output_dim}"
        )
    rng = np.random.default_rng(config.seed)
    start = time.perf_counter()
    lows, highs = prop.low[None, :].copy(), prop.high[None, :].copy()
    found_lo, found_hi, found_proven = [], [], []
    safe_lo, safe_hi = [], []
    conservative = config.reading == "conservative"
    open_lo, open_hi, open_frac = [], [], []
    examined, depth, stopped = 0, 0, "done"
    n = config.samples
    m = min(n, config.screen) if config.screen else n
    kernel = network.kernel_args(prop) if config.compiled else None
    # boxes whose samples go through one forward pass (compiled: one call, which runs in blocks of 32)
    per_pass = max(1, (config.chunk if kernel is None else 4 * config.chunk) // m)
    generations = config.inherit if kernel is not None else 0
    # the compiled path hands each child its ancestors' fresh screen points that lie in it (drawn
    # again from their seeds): per generation and frontier box, the ancestor's box, seed, fresh
    # count and screen labels; a root has none
    ancestors = [_Parents.none(1, d, m) for _ in range(generations)]

    def reference_draw(lo, hi, count):
        """``count`` numpy-drawn points per box and whether each is unsafe, by the torch network."""
        lo32, width32 = lo.astype(np.float32), (hi - lo).astype(np.float32)
        points = lo32[:, None, :] + width32[:, None, :] * rng.random((len(lo), count, d), dtype=np.float32)
        flat = points.reshape(-1, d)
        margins = np.concatenate(
            [prop.margin(network(flat[i : i + config.chunk])) for i in range(0, len(flat), config.chunk)]
        )
        return points, (margins > 0).reshape(len(lo), count)

    def screen(lo, hi, lineage):
        """The first ``m`` samples of each box, the inherited ones first: points, labels, seeds,
        how many were inherited, and how many are unsafe (fresh, all)."""
        if kernel is None:
            points, unsafe = reference_draw(lo, hi, m)
            count = unsafe.sum(axis=1)
            return points, unsafe, None, np.zeros(len(lo), np.int64), np.stack([count, count], axis=1)
        k = len(lo)
        points, flags = np.empty((k, m, d), dtype=np.float32), np.empty((k, m), dtype=np.uint8)
        inherited = np.zeros(k, dtype=np.int64)
        lo, hi = np.ascontiguousarray(lo), np.ascontiguousarray(hi)
        for ancestor in lineage:  # at most half inherited: fractions read the fresh ones
            if ancestor.fresh.any():
                _enumeration.inherit(d, lo, hi, *ancestor.arrays(), m // 2, points, flags, inherited)
        # fewer inherited, so that the fresh ones fill whole blocks of the kernel's (none evaluated in vain)
        short = -(m - inherited) % _enumeration.BLOCK
        inherited = np.where(inherited >= short, inherited - short, inherited)
        seeds = _seeds(rng, k)
        tally = np.empty((k, 2), dtype=np.int64)
        _enumeration.draw(*kernel, lo, hi, seeds, inherited, points, flags, tally)
        return points, flags, seeds, inherited, tally

    def more_like(lo, hi, counts, unsafe, points=None, flags=None):
        """``counts`` more samples per box, all of them labelled ``unsafe``?  (agree, drawn): how many
        agreed and how many were drawn; the compiled draw stops at a box's first dissenter, once
        the first ``keep`` are drawn: those replace ``points``/``flags`` (``(k, keep, d)``,
        ``(k, keep)``) where given, for the split of a box that failed."""
        if kernel is not None:
            keep = 0 if points is None else points.shape[1]
            p = np.zeros((len(lo), 0, d), np.float32) if points is None else np.ascontiguousarray(points)
            f = np.zeros((len(lo), 0), np.uint8) if flags is None else np.ascontiguousarray(flags, dtype=np.uint8)
            drawn, agree = np.empty(len(lo), np.int64), np.empty(len(lo), np.int64)
            counts = np.ascontiguousarray(counts, dtype=np.int64)
            seeds = _seeds(rng, len(lo))
            _enumeration.until(*kernel, np.ascontiguousarray(lo), np.ascontiguousarray(hi), counts, seeds,
                               int(unsafe), keep, p, f, drawn, agree)  # fmt: skip
            if points is not None:
                points[...], flags[...] = p, f.view(bool)
            return agree, drawn
        count = int(counts[0])  # the reference draws the same number for every box
        more_points, more = reference_draw(lo, hi, count)
        if points is not None:
            take = points.shape[1]
            points[...], flags[...] = more_points[:, :take], more[:, :take]
        return (more if unsafe else ~more).sum(axis=1), np.full(len(lo), count)

    while len(lows):
        over_time = config.time_budget is not None and time.perf_counter() - start > config.time_budget
        if over_time or examined + len(lows) > config.max_boxes:
            stopped = "time_budget" if over_time else "max_boxes"
            open_lo.append(lows)
            open_hi.append(highs)
            open_frac.append(np.full(len(lows), np.nan))
            break
        examined += len(lows)
        if config.interval_bounds:
            g_lo, g_hi = prop.margin_bounds(*network.bounds(lows, highs))
            sure = g_lo > 0
            found_lo.append(lows[sure])
            found_hi.append(highs[sure])
            found_proven.append(np.ones(int(sure.sum()), dtype=bool))
            keep = ~sure & (g_hi > 0)  # g_hi <= 0: not one unsafe point in the box
            if conservative:
                safe_lo.append(lows[g_hi <= 0])
                safe_hi.append(highs[g_hi <= 0])
            lows, highs, ancestors = lows[keep], highs[keep], [a.take(keep) for a in ancestors]
        last = depth >= config.max_depth
        children_lo, children_hi, children_ancestors = [], [], []
        for s in range(0, len(lows), per_pass):
            lo, hi = lows[s : s + per_pass], highs[s : s + per_pass]
            lineage = [a.take(slice(s, s + per_pass)) for a in ancestors]
            points, flags, seeds, inherited, tally = screen(lo, hi, lineage)
            unsafe = flags.view(bool)
            fresh, fresh_unsafe = m - inherited, tally[:, 0]
            fraction = fresh_unsafe / fresh  # the fresh samples' share: the inherited ones are not a fair sample
            accept = tally[:, 1] == m  # every screen sample unsafe, the inherited ones too
            need = n - fresh  # acceptance counts fresh samples only: n of them
            replaced = np.zeros(len(lo), dtype=bool)
            idx = np.flatnonzero(accept & (need > 0))  # only candidates for acceptance need every sample
            if len(idx):
                agree, drawn = more_like(lo[idx], hi[idx], need[idx], True)
                fraction[idx] = (fresh_unsafe[idx] + agree) / (fresh[idx] + drawn)
                accept[idx] = agree == need[idx]
            found_lo.append(lo[accept])
            found_hi.append(hi[accept])
            found_proven.append(np.zeros(int(accept.sum()), dtype=bool))
            if conservative:  # safe only on every sample; nothing dropped on a low fraction
                safe = tally[:, 1] == 0
                idx = np.flatnonzero(safe & (need > 0))
                if len(idx):
                    # where only the later samples met unsafe points, the split reads those
                    take = min(m, n - m)
                    sub_points, sub_flags = points[idx, :take], unsafe[idx, :take]
                    agree, drawn = more_like(lo[idx], hi[idx], need[idx], False, sub_points, sub_flags)
                    points[idx, :take], unsafe[idx, :take] = sub_points, sub_flags
                    fraction[idx] = (drawn - agree) / (fresh[idx] + drawn)
                    safe[idx] = agree == need[idx]
                    replaced[idx] = True  # their points are no longer the ones their seed draws
                safe_lo.append(lo[safe])
                safe_hi.append(hi[safe])
                go_on = ~accept & ~safe
            else:
                go_on = ~accept & (fraction >= config.p_min) & (fraction > 0)
            if last:
                open_lo.append(lo[go_on])
                open_hi.append(hi[go_on])
                open_frac.append(fraction[go_on])
            elif go_on.any():
                if kernel is None:
                    c_lo, c_hi = _split(lo[go_on], hi[go_on], points[go_on], unsafe[go_on])
                else:  # the samples read where they are, not copied
                    c_lo, c_hi = _split_compiled(lo, hi, points, unsafe, np.flatnonzero(go_on))
                children_lo.append(c_lo)
                children_hi.append(c_hi)
                if generations:  # a box whose points were replaced has none its seed would draw again
                    own = _Parents(lo, hi, seeds, np.where(replaced, 0, fresh), inherited, flags)
                    lineage = [own, *lineage][:generations]
                    children_ancestors.append([a.take(go_on).twice() for a in lineage])
        if last or not children_lo:
            break
        lows, highs = np.concatenate(children_lo), np.concatenate(children_hi)
        ancestors = [_Parents.join([c[g] for c in children_ancestors]) for g in range(generations)]
        depth += 1

    def stack(parts, shape):
        return np.concatenate(parts) if parts else np.zeros(shape)

    return EnumerationResult(
        prop,
        config,
        stack(found_lo, (0, d)),
        stack(found_hi, (0, d)),
        stack(found_proven, (0,)).astype(bool),
        stack(open_lo, (0, d)),
        stack(open_hi, (0, d)),
        stack(open_frac, (0,)),
        examined,
        depth + 1,
        time.perf_counter() - start,
        stopped,
        stack(safe_lo, (0, d)),
        stack(safe_hi, (0, d)),
    )
