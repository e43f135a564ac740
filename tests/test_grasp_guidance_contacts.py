"""evals/grasp_guidance_contacts.py's squeeze-contact counts on hand-made cases: a hand closed around a cylinder
has hand points in the 5 mm band and squeezes finger joints; the same hand far from the object has neither."""

from __future__ import annotations

import numpy as np

from tests._grasp_cases import close_grasp, cylinder_object, get_hand


import grasp_guidance_contacts as ggc  # noqa: E402


def test_closed_grasp_has_band_contacts_and_a_far_hand_has_none():
    from sdjax.sim import build_grasp_scene

    hand, obj = get_hand(), cylinder_object()
    scene = build_grasp_scene(hand, obj)
    closed = close_grasp(hand, obj)
    far = closed.copy()
    far[:3] += np.array([0.0, 0.0, 0.3])  # 30 cm above: nothing within 5 mm
    st = ggc.contact_stats(scene, np.stack([closed, far]))
    assert st["band_points"][0] >= 10 and st["squeezed_joints"][0] >= 6, st
    assert st["band_points"][1] == 0 and st["squeezed_joints"][1] == 0, st
    assert st["squeezed_joints"][0] <= 22  # only finger joints are squeezed
