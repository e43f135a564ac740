"""Headless Chromium opens the viewer page and the screenshot shows the rendered grasp scene, not a blank canvas.

Needs the Debian package ``chromium`` (``apt-get install -y chromium``); skipped with that reason if it is missing.
"""

import numpy as np
import pytest

from sdjax.viz.browser import content_fraction, find_chromium

pytestmark = pytest.mark.skipif(find_chromium() is None, reason="chromium not installed: apt-get install -y chromium")


def test_content_fraction_counts_non_background():
    img = np.full((10, 10, 3), 255, np.uint8)
    assert content_fraction(img) == 0.0
    img[:3, :5] = (40, 200, 60)
    assert content_fraction(img) == pytest.approx(0.15)
    assert content_fraction(img, region=(0, 0.5, 0, 1.0)) == pytest.approx(15 / 50)  # left half: 15 of 50 px


def test_screenshot_shows_scene(tmp_path):
    from sdjax.viz import view
    from sdjax.viz._grasp_scene import PASS_RGB
    from sdjax.viz.browser import screenshot

    q = np.zeros((1, 33))
    q[0, 3:9] = [1, 0, 0, 0, 1, 0]
    q[0, 0:3] = [0.0, 0.1, -0.3]
    data = {"kind": np.array("grasps"), "qpos": q, "object_name": np.array(["006_mustard_bottle"]),
            "success": np.array([True])}
    with view(data, fps=0) as v:
        # The GUI panel is hidden so that only the 3-D canvas is counted.
        img, frac = screenshot(v.url, tmp_path / "shot.png", width=640, height=480, timeout=120, hide_gui=True,
                               region=(0, 1, 0, 1), min_fraction=0.05)
    assert (tmp_path / "shot.png").is_file()
    assert frac > 0.05, f"only {frac:.3%} of the canvas differs from the background"
    # The hand is drawn in the 'pass' green: many canvas pixels are close to that hue (shaded: g dominant).
    canvas = img.reshape(-1, 3).astype(int)
    greenish = (canvas[:, 1] > canvas[:, 0] + 40) & (canvas[:, 1] > canvas[:, 2] + 40)
    assert greenish.sum() > 500, f"{greenish.sum()} green pixels; expected the green (pass) hand {PASS_RGB}"
    # And the object's beige is there too (r > b by a margin, not grey, not green).
    beige = (canvas[:, 0] > 150) & (canvas[:, 0] > canvas[:, 2] + 20) & (canvas[:, 1] < canvas[:, 0] + 5)
    assert beige.sum() > 200


def test_screenshot_shows_pose_body(tmp_path):
    """A pose result (the built-in body standing, no scene) renders as the body's blue, not a blank canvas."""
    import jax.numpy as jnp

    from sdjax.bodies.builtin import builtin_vertices, load_builtin_body, standing_pose
    from sdjax.viz import view
    from sdjax.viz.browser import screenshot

    body = load_builtin_body()
    v, _ = builtin_vertices(body, jnp.asarray(standing_pose(), jnp.float32))
    data = {"kind": np.array("pose"), "vertices": np.asarray(v)[None], "faces": np.asarray(body.faces)}
    with view(data, fps=0) as vw:
        img, frac = screenshot(vw.url, tmp_path / "pose.png", width=640, height=480, timeout=120, hide_gui=True,
                               region=(0, 1, 0, 1), min_fraction=0.01)
    assert frac > 0.01, f"only {frac:.3%} of the canvas differs from the background"  # a thin body: ~2 %
    canvas = img.reshape(-1, 3).astype(int)
    blue = (canvas[:, 2] > canvas[:, 0] + 30) & (canvas[:, 2] > canvas[:, 1] + 15)  # BODY_RGB (150, 170, 230), shaded
    assert blue.sum() > 500, f"{blue.sum()} blue pixels; expected the body"
