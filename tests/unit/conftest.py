"""Fixtures shared by the unit tests: the paper preset and its full model (built once), and
the short conveyor the calibration tests fit on (its truth and virtual runs made once)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.model.chain import build_model


@pytest.fixture(scope="session")
def cfg():
    """The ``paper`` preset (modules may define their own ``cfg``)."""
    return load_preset("paper")


@pytest.fixture(scope="session")
def full(cfg):
    """The full-resolution model of ``cfg``."""
    return build_model(cfg)


@pytest.fixture(scope="session")
def short_face_runs():
    """A 40-pitch paper conveyor, a prototype truth of it at 0.85 x the configured
    pretension (1.6 s, 4 sensors), and the virtual runs of a calibration over the
    pretension (3 runs of 1.6 s: each prototype run's settling costs a few seconds), with
    no phase features (0.6 s of steady running is under two pocket cycles, too little to
    fit them on three runs; benchmarks/prototype_variants.py judges them on 5 s runs).

    Returns ``(cfg, model, truth, data, layout, settings, runs)``.
    """
    from chaintension.io.sensors import layout_from_config, synthesize
    from chaintension.observe import CalibrationSettings
    from chaintension.observe.calibration_runs import virtual_runs
    from chaintension.observe.pipeline import record_layout
    from chaintension.simulation.run import simulate

    cfg = load_preset("paper")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor,
                                                   centre_distance=40 * cfg.chain.pitch))
    truth_cfg = cfg.replace(conveyor=dataclasses.replace(
        cfg.conveyor, pretension=0.85 * cfg.conveyor.pretension))
    truth = simulate(build_model(truth_cfg), duration=1.6, plant="prototype").to_xarray()
    model = build_model(cfg)
    data = synthesize(truth, layout_from_config(cfg, q=4), rng=np.random.default_rng(1))
    layout = record_layout(model, data)
    settings = CalibrationSettings(duration=1.6, vary=("pretension",), phase_harmonics=0)
    return cfg, model, truth, data, layout, settings, virtual_runs(cfg, layout, settings)
