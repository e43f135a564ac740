"""Success guidance: the grasp scorer's logit as an optimization-guidance objective of the diffusion sampler.

SceneDiffuser guides sampling with the gradient of an objective phi(x) on the posterior mean (``sdjax.diffusion``).
The penetration objective (``sdjax.tasks.grasp.PenetrationObjective``) only pushes the hand out of the object;
almost every sampled grasp that fails the physics test instead lets the object go while the fingers close
(``sdjax.sim.failure_phases``). :class:`ScoreObjective` guides toward what the test rewards: phi is the logit of a
:class:`~sdjax.synth.GraspScorer` trained on physics verdicts (``evals/grasp_scorer.py``), computed from the
features of ``sdjax.synth.grasp_features`` of the de-normalised sample, back-transformed into the object's frame.
It is per sample and differentiable, like every guide (classifier guidance with a learned verdict predictor).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sdjax.synth._quality import grasp_features
from sdjax.tasks.grasp import GraspNormalizer, back_transform


@dataclasses.dataclass(frozen=True, eq=False)
class ScoreObjective:
    """phi(x, cond) = scorer logit of one sample, to be raised.

    ``x`` is (1, 27) normalised, in the frame of the rotated object with the hand rotation at identity (the
    training frame); ``cond`` holds ``obj_index`` () int and ``obj_rot`` (3, 3). ``sh`` is the synthesizer's hand
    (``build_synth_hand``), ``objs`` the objects stacked in their own frames (``stack_objects``), ``scorer`` a
    ``GraspScorer``. Hashing is by identity, so one instance = one compiled sampler.
    """

    sh: object  # sdjax.synth.SynthHand
    objs: object  # sdjax.synth.SynthObject, stacked over objects
    scorer: object  # sdjax.synth.GraspScorer
    normalizer: GraspNormalizer

    def qpos(self, x: jax.Array, cond: dict) -> jax.Array:
        """(33,) object-frame grasp of the normalised sample ``x`` (1, 27)."""
        return back_transform(self.normalizer.denormalize(x.reshape(-1)[:27]), cond["obj_rot"])

    def __call__(self, x: jax.Array, cond: dict) -> jax.Array:
        obj = jax.tree_util.tree_map(lambda a: a[cond["obj_index"]], self.objs)
        return jnp.asarray(self.scorer.logit(grasp_features(self.sh, obj, self.qpos(x, cond), self.scorer.squeeze)))
