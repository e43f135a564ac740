"""Every experiment's named presets resolve against its config: each dotted key names a real field, the value lands
in the resolved config, and a misspelt key is rejected with the known fields listed."""

from __future__ import annotations

import pytest

import experiments


def _get(cfg, dotted: str):
    for part in dotted.split("."):
        cfg = getattr(cfg, part)
    return cfg


CASES = [(name, preset) for name in experiments.names()
         for preset in sorted(getattr(experiments.get(name), "PRESETS", {}))]


def test_every_experiment_has_a_demo_sized_preset_somewhere():
    assert CASES, "no experiment defines PRESETS"
    assert any(p == "demo" for _, p in CASES)


@pytest.mark.parametrize("name,preset", CASES, ids=[f"{n}:{p}" for n, p in CASES])
def test_preset_resolves_and_applies_its_values(name, preset):
    cfg = experiments.load_config(name, preset)
    for key, value in experiments.get(name).PRESETS[preset].items():
        got = _get(cfg, key)
        if isinstance(value, (list, tuple)):
            assert tuple(got) == tuple(value), (key, got, value)
        elif isinstance(value, float):
            assert got == pytest.approx(value), (key, got, value)
        elif not isinstance(value, dict):
            assert got == value, (key, got, value)


def test_user_overrides_win_over_the_preset_and_typos_are_rejected():
    cfg = experiments.load_config("grasp_multidex", "cpu", {"train.batch_size": 8})
    assert cfg.train.batch_size == 8
    assert cfg.model.n_points == experiments.get("grasp_multidex").PRESETS["cpu"]["model.n_points"]
    with pytest.raises(ValueError, match="unknown config field"):
        experiments.load_config("grasp_multidex", "cpu", {"train.batchsize": 8})
    with pytest.raises(ValueError, match="has no preset"):
        experiments.load_config("grasp_multidex", "no_such_preset")
