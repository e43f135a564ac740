"""A learned predictor of the physics verdict from :mod:`sdjax.synth._quality` features.

``GraspScorer`` is a small MLP (F -> hidden -> ... -> 1 logit) over standardised features, trained with binary
cross-entropy on grasps whose verdicts are known (the synthesizer's candidates, or a model's evaluated samples, both
carry them). It is a pure pytree, so ``logit`` jits, vmaps and differentiates; ``save`` / ``load_scorer`` write
and read one ``.npz``.

The features are geometric (distances, depths, net pushes of the near contacts), not object identities, so a scorer
trained on some objects applies to others; ``evals/grasp_scorer.py`` measures its ROC AUC on held-out objects.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from scipy.stats import rankdata


@struct.dataclass
class GraspScorer:
    """Standardisation and MLP weights (``layers`` = 0 in :func:`train_scorer` is logistic regression).

    Attributes:
      mean, std: (F,) feature standardisation.
      weights: tuple of (in, out) matrices; biases: tuple of (out,) vectors (the last layer has out = 1).
      feature_names: static, the features' names (``sdjax.synth.feature_names``), checked on use.
    """

    mean: jax.Array
    std: jax.Array
    weights: tuple
    biases: tuple
    feature_names: tuple[str, ...] = struct.field(pytree_node=False, default=())

    @property
    def squeeze(self) -> bool:
        """Whether the scorer reads the squeeze-target features (``grasp_features(..., squeeze=True)``)."""
        from sdjax.synth._quality import uses_squeeze

        return uses_squeeze(self.feature_names)

    def logit(self, features: jax.Array) -> jax.Array:
        """(..., F) features -> (...) logit of passing the test."""
        h = (features - self.mean) / self.std
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w + b
            if i < len(self.weights) - 1:
                h = jax.nn.silu(h)
        return h[..., 0]

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrs = {"mean": np.asarray(self.mean), "std": np.asarray(self.std),
                "feature_names": np.asarray(self.feature_names)}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrs[f"w{i}"], arrs[f"b{i}"] = np.asarray(w), np.asarray(b)
        np.savez(path, kind="grasp_scorer", layers=len(self.weights), **arrs)
        return path


def load_scorer(path) -> GraspScorer:
    """Read a scorer written by ``GraspScorer.save``."""
    z = np.load(path)
    if "kind" not in z.files or str(z["kind"]) != "grasp_scorer":
        raise ValueError(f"{path}: not a grasp scorer file (write one with `python evals/grasp_scorer.py`)")
    n = int(z["layers"])
    return GraspScorer(mean=jnp.asarray(z["mean"]), std=jnp.asarray(z["std"]),
                       weights=tuple(jnp.asarray(z[f"w{i}"]) for i in range(n)),
                       biases=tuple(jnp.asarray(z[f"b{i}"]) for i in range(n)),
                       feature_names=tuple(str(s) for s in z["feature_names"]))


def roc_auc(score: np.ndarray, label: np.ndarray) -> float:
    """Area under the ROC curve (the probability that a random positive scores above a random negative; ties
    count half). NaN when one class is absent."""
    score, label = np.asarray(score, np.float64), np.asarray(label, bool)
    pos, neg = int(label.sum()), int((~label).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    ranks = rankdata(score)  # ties share their average rank
    return float((ranks[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def init_scorer(key: jax.Array, features: np.ndarray, hidden: int = 32, layers: int = 1,
                feature_names: tuple[str, ...] = ()) -> GraspScorer:
    """An untrained scorer standardised to ``features`` (N, F)."""
    x = np.asarray(features, np.float32)
    mean, std = x.mean(0), x.std(0) + 1e-3
    sizes = [x.shape[1]] + [hidden] * layers + [1]
    ks = jax.random.split(key, len(sizes) - 1)
    ws = tuple(jax.random.normal(k, (a, b)) * np.sqrt(1.0 / a) for k, a, b in zip(ks, sizes[:-1], sizes[1:]))
    bs = tuple(jnp.zeros(b) for b in sizes[1:])
    return GraspScorer(mean=jnp.asarray(mean), std=jnp.asarray(std), weights=ws, biases=bs,
                       feature_names=tuple(feature_names))


def train_scorer(features: np.ndarray, labels: np.ndarray, *, steps: int = 2000, lr: float = 3e-3,
                 weight_decay: float = 1e-4, hidden: int = 32, layers: int = 1, batch: int = 512, seed: int = 0,
                 feature_names: tuple[str, ...] = ()) -> GraspScorer:
    """Fit a scorer to ``features`` (N, F) and boolean ``labels`` (N,) with class-balanced binary cross-entropy
    (AdamW, minibatches of ``batch``). The small default (one hidden layer of 32) generalised best to unseen objects
    among the sizes tried (docs/results/grasp_scorer.json): two layers of 128 overfit the 48 training objects."""
    x = jnp.asarray(features, jnp.float32)
    y = jnp.asarray(labels, jnp.float32)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f"features (N, F) and labels (N,) expected, got {x.shape} and {y.shape}")
    p = float(jnp.clip(y.mean(), 1e-3, 1 - 1e-3))
    w_pos, w_neg = 0.5 / p, 0.5 / (1 - p)
    key = jax.random.PRNGKey(seed)
    model = init_scorer(key, np.asarray(x), hidden, layers, feature_names)
    params = (model.weights, model.biases)
    opt = optax.adamw(optax.cosine_decay_schedule(lr, steps), weight_decay=weight_decay)
    state = opt.init(params)

    def loss(params, xb, yb):
        m = model.replace(weights=params[0], biases=params[1])
        z = m.logit(xb)
        ll = yb * w_pos * jax.nn.log_sigmoid(z) + (1 - yb) * w_neg * jax.nn.log_sigmoid(-z)
        return -jnp.mean(ll)

    @jax.jit
    def step(params, state, k):
        idx = jax.random.randint(k, (batch,), 0, x.shape[0])
        g = jax.grad(loss)(params, x[idx], y[idx])
        upd, state = opt.update(g, state, params)
        return optax.apply_updates(params, upd), state

    for k in jax.random.split(jax.random.fold_in(key, 1), steps):
        params, state = step(params, state, k)
    return model.replace(weights=params[0], biases=params[1])
