"""Where a failing grasp let go (``sdjax.sim.failure_phases``): verdicts built by the shared pass rule from
hand-written object trajectories."""

import numpy as np

from sdjax.sim import SCENEDIFFUSER, STRICT, failure_phases, phase_counts, verdicts_from_trajectories


def _trajectories(pr, moves):
    """(B, frames + 1, 3) object origins: grasp b jumps by moves[b][phase] m along x at the end of each phase
    (phase 0 = squeeze / settle, 1..6 = the load directions)."""
    n = pr.settle_frames + 6 * pr.phase_frames
    ends = pr.settle_frames + pr.phase_frames * np.arange(7)
    out = np.zeros((len(moves), n + 1, 3))
    for b, m in enumerate(moves):
        for ph, d in enumerate(m):
            out[b, ends[ph]:, 0] += d
    return out


def test_each_failure_is_named_by_its_first_cause():
    pr = SCENEDIFFUSER
    moves = [[0.0] * 7,                                  # holds
             [0.05, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0],      # thrown out in the squeeze, so the first push moves it
             [0.0, 0.0, 0.0, 0.03, 0.0, 0.0, 0.0],       # lost to the +y push (third phase)
             [0.0, 0.03, 0.03, 0.0, 0.0, 0.0, 0.0],      # +x first
             [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.03],       # -z, the last
             [0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]       # moved in the squeeze but held every push: a pass
    v = verdicts_from_trajectories(_trajectories(pr, moves), np.zeros(6), np.zeros((6, 30)), np.ones(6, bool), pr,
                                   "mujoco")
    labels = failure_phases(v, pr.max_displacement)
    assert list(labels) == ["pass", "squeeze", "+y", "+x", "-z", "pass"]
    assert v.success.tolist() == [True, False, False, False, False, True]  # the squeeze alone is no verdict


def test_non_finite_and_strict_penetration_take_precedence():
    pr = STRICT
    moves = [[0.0, 0.03] + [0.0] * 5, [0.0] * 7, [0.0] * 7]
    finite = np.array([False, True, True])
    init_pen = np.array([0.0, 0.01, 0.001])  # the second starts 10 mm deep (> 5 mm)
    v = verdicts_from_trajectories(_trajectories(pr, moves), init_pen, np.zeros((3, 30)), finite, pr, "mujoco")
    labels = failure_phases(v, pr.max_displacement, pr.max_init_penetration)
    assert list(labels) == ["non-finite", "penetration", "pass"]
    counts = phase_counts(labels)
    assert counts["non-finite"] == 1 and counts["penetration"] == 1 and counts["pass"] == 1
    assert sum(counts.values()) == 3 and list(counts)[:4] == ["pass", "non-finite", "penetration", "squeeze"]
