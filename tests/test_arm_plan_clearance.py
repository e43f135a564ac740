"""evals/arm_plan_clearance.py: the setting grammar, and the chord clearance on a hand-made scene."""


import numpy as np
import pytest


import arm_plan_clearance as apc  # noqa: E402


def test_parse_setting():
    assert apc.parse_setting("none") == {"guidance": "none", "collision_scale": 0.0, "collision_chord": 0,
                                         "collision_margin": 0.03, "collision_inner": 1,
                                         "collision_t_max": -1, "collision_frames": 16, "collision_clip": 0.1,
                                         "collision_relax": False}
    s = apc.parse_setting("goal+col2.5+chord8+inner4+margin0.05+tmax10+frames10+clip0.3+relax")
    assert s == {"guidance": "all_frame_exp", "collision_scale": 2.5, "collision_chord": 8,
                 "collision_margin": 0.05, "collision_inner": 4, "collision_t_max": 10, "collision_frames": 10,
                 "collision_clip": 0.3, "collision_relax": True}
    for bad in ("goal+chord4", "foo", "goal+colx", "goal+speed3", "goal+col1+frames1.5"):
        with pytest.raises(ValueError):
            apc.parse_setting(bad)


def test_chord_clearance_sees_a_box_between_clear_frames():
    """Frames at joint-1 angles -0.8 and +0.8 clear a box placed at the hand of the midpoint configuration; the
    chord between them does not (negative clearance), and a far-away box leaves it clear."""
    import jax.numpy as jnp

    from sdjax.data import tabletop as tt
    from sdjax.robots import franka

    model = franka.load_franka()
    qa = np.asarray(franka.Q_READY, np.float32).copy(); qa[0] -= 0.8
    qb = np.asarray(franka.Q_READY, np.float32).copy(); qb[0] += 0.8
    c = franka.sphere_centers(model, jnp.asarray((qa + qb) / 2))
    hand = np.asarray(c[np.asarray(model.sphere_link) == 7]).mean(0)

    def scene(center):
        K = 8
        kind = np.full(K, tt.EMPTY, np.int32); kind[0] = tt.BOX
        pos = np.zeros((K, 3)); pos[0] = center
        size = np.zeros((K, 3)); size[0] = 0.04
        return tt.TabletopScene(kind=kind, pos=pos, size=size, yaw=np.zeros(K), seed=0)

    q = np.tile(qb[None, None], (2, 20, 1)); q[:, 0] = qa
    cl = apc.chord_clearance(model, [scene(hand), scene(hand + np.array([0.0, 0.0, 0.6]))], q)
    assert cl[0] < 0 < cl[1]
