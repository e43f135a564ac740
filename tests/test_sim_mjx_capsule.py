"""``sdjax.sim._mjx_capsule``: MJX's capsule-convex routine misses hand-object contacts that C MuJoCo finds; the
fallback restores them without adding contacts C MuJoCo does not have (one collision pass, dataset grasps)."""

from __future__ import annotations

import json

import pytest


@pytest.mark.mjx
def test_fallback_restores_missed_capsule_contacts(tmp_path):
    from mjx_contact_coverage import main

    out = tmp_path / "cov.json"
    main(["--objects", "contactdb+cylinder_small", "--per-object", "12", "--variants", "padded,padded+fallback",
          "--out", str(out)])
    rows = {r["variant"]: r for r in json.loads(out.read_text())}
    plain, fixed = rows["padded"], rows["padded+fallback"]
    assert plain["pairs_touching_c"] == fixed["pairs_touching_c"] > 20
    assert plain["pairs_missed_mjx"] > 0 and plain["missed_by_kind"].get("box", 0) == 0  # the capsule routine
    assert fixed["pairs_missed_mjx"] == 0 and fixed["pairs_touching_mjx_only"] == 0
    assert fixed["both_abs_diff_mm_median"] < 0.05


def test_overlap_test_on_closed_forms():
    """Segment vs unit cube: inside, crossing, near a face, near an edge, and clear of it."""
    import jax.numpy as jnp
    import trimesh

    from sdjax.sim._mjx_capsule import _overlaps, plane_distances

    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    faces = jnp.asarray(box.vertices[box.faces])
    normals = jnp.asarray(box.face_normals)
    edges = jnp.asarray(box.vertices[box.edges_unique])
    r = 0.1
    cases = {  # (a, b) -> overlaps
        ((0.0, 0.0, 0.0), (0.1, 0.0, 0.0)): True,  # inside
        ((-2.0, 0.0, 0.0), (2.0, 0.0, 0.0)): True,  # crosses, both ends outside
        ((0.0, 0.0, 0.58), (0.1, 0.0, 0.58)): True,  # 8 cm above the top face: within r
        ((0.0, 0.0, 0.65), (0.1, 0.0, 0.65)): False,  # 15 cm above it
        ((0.55, -0.2, 0.55), (0.55, 0.2, 0.55)): True,  # beside an edge, 7 cm from it
        ((0.61, -0.2, 0.61), (0.61, 0.2, 0.61)): False,  # 16 cm from that edge, 11 cm from both faces' planes
    }
    for (a, b), want in cases.items():
        pa, pb = jnp.asarray(a), jnp.asarray(b)
        d = plane_distances(jnp.stack([pa, pb]), faces, normals)
        got = bool(_overlaps(pa, pb, r, d, faces, normals, edges))
        assert got == want, f"segment {a} -> {b}: expected overlaps={want}"


def test_protocol_switch_patches_only_while_compiling():
    from mujoco.mjx._src import collision_convex as cc

    from sdjax.sim import GraspProtocol
    from sdjax.sim._mjx_backend import contact_routines
    from sdjax.sim._mjx_capsule import capsule_convex_fallback

    before = cc._capsule_convex
    with contact_routines(GraspProtocol(mjx_capsule_fallback=True)):
        assert cc._capsule_convex is capsule_convex_fallback
    assert cc._capsule_convex is before is not capsule_convex_fallback
    with contact_routines(GraspProtocol()):
        assert cc._capsule_convex is before
