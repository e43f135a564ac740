"""The body interface the human tasks use, for the built-in body and SMPL-X alike.

A body is a pytree with ``num_vertices``, ``faces`` (F, 3), ``part_mask`` (7, V) and ``contact_mask`` (V,);
:func:`body_surface` poses it, :func:`body_pose_dim` gives its pose size (27 built-in, 79 SMPL-X),
:func:`body_name` the name results record ("builtin" / "smplx").
"""

from __future__ import annotations

import jax

from sdjax.bodies.builtin import POSE_DIM, BuiltinBody, builtin_vertices
from sdjax.bodies.smplx_body import SMPLX_POSE_DIM, SMPLXBody, smplx_body_vertices

__all__ = ["body_surface", "body_pose_dim", "body_name"]


def _check(body):
    if not isinstance(body, (BuiltinBody, SMPLXBody)):
        raise TypeError(f"body: expected a BuiltinBody or SMPLXBody, got {type(body).__name__}")


def body_surface(body, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Posed vertices (V, 3) m and unit outward normals (V, 3) of one pose x (D,) of ``body``."""
    _check(body)
    if isinstance(body, SMPLXBody):
        return smplx_body_vertices(body, x)
    return builtin_vertices(body, x)


def body_pose_dim(body) -> int:
    """Pose vector size: 27 for the built-in body, 79 for SMPL-X."""
    _check(body)
    return SMPLX_POSE_DIM if isinstance(body, SMPLXBody) else POSE_DIM


def body_name(body) -> str:
    """"smplx" or "builtin"."""
    _check(body)
    return "smplx" if isinstance(body, SMPLXBody) else "builtin"
