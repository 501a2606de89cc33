"""Process noise fitted to a record (``chaintension.observe.tuning``)."""

from __future__ import annotations

import numpy as np
import pytest

from chaintension.cli import main
from chaintension.errors import DataError
from chaintension.io.sensors import equal_interval_layout, synthesize, write_sensor_table
from chaintension.observe import ObserverNoise, design_observer
from chaintension.observe.estimator import estimate
from chaintension.observe.pipeline import estimate_from_data
from chaintension.observe.tuning import mean_nis, tune_force_noise
from chaintension.simulation.run import simulate


@pytest.fixture(scope="module")
def model(full):
    return full.lumped(4)


@pytest.fixture(scope="module")
def layout(model, cfg):
    return equal_interval_layout(model, 8, cfg.sensors)


@pytest.fixture(scope="module")
def truths(full):
    return {"lumped": simulate(full, duration=3.0, plant="lumped", solver="bdf").to_xarray(),
            "prototype": simulate(full, duration=3.0, plant="prototype").to_xarray()}


def _scores(model, layout, truth, data, noise):
    res = estimate(design_observer(model, layout, noise=noise), data)
    late = res.time >= 1.0
    err = res.tension[late] - truth["tension"].values[late][:, model.table.contact_origin]
    std = res.tension_std[late]
    return (float(np.sqrt(np.mean(err**2))), float(np.mean(np.abs(err) <= std)),
            float(np.mean(np.abs(err) <= 2 * std)))


def test_tuning_follows_the_mismatch_between_model_and_truth(model, layout, truths):
    """Against the lumped truth the model matches, the innovations are consistent with
    almost no process noise (the grid's low end) and the error falls by 10x; against the
    prototype, whose chordal ripple no model has, the tuned noise is large and the
    2-sigma band covers the error. Measured: lumped 372 -> 30 N, 2-sigma 99.9 %;
    prototype force 41 N/sqrt(Hz), 1-sigma 90 %, 2-sigma 98 %."""
    tuned = {}
    for name, truth in truths.items():
        data = synthesize(truth, layout, rng=np.random.default_rng(0))
        tn = tune_force_noise(model, layout, data)
        assert np.all(np.diff(tn.nis) < 0)  # more process noise, smaller NIS
        tuned[name] = tn
        rms_default, _, _ = _scores(model, layout, truth, data, None)
        rms_tuned, cov1, cov2 = _scores(model, layout, truth, data, tn.noise)
        if name == "lumped":
            assert tn.bounded == "low" and 0.9 < tn.nis_tuned < 1.1
            assert rms_tuned < 0.2 * rms_default
            assert cov2 > 0.99
        else:
            assert tn.bounded is None and abs(tn.nis_tuned - 1) < 0.1
            assert cov2 > 0.95 and cov1 > 0.8
    assert tuned["prototype"].noise.force > 100 * tuned["lumped"].noise.force
    # pretension and resistance intensities are kept
    assert tuned["lumped"].noise.pretension == ObserverNoise().pretension


def test_mean_nis_is_the_normalised_innovation_power(model, layout, truths):
    data = synthesize(truths["lumped"], layout, rng=np.random.default_rng(1))
    design = design_observer(model, layout)
    res = estimate(design, data)
    s = design.system
    var = np.einsum("ij,jk,ik->i", s.H, design.gain.P_prior, s.H) + 1.0
    late = res.time >= 1.0
    nu = res.residual[late][:, :-2] / s.y_sigma[:-2]
    assert mean_nis(design, res) == pytest.approx(np.mean(nu**2 / var[:-2]), rel=1e-12)


@pytest.mark.parametrize("grid", [(1.0,), (1.0, 1.0), (3.0, 1.0), (-1.0, 1.0)])
def test_bad_grid_is_refused(model, layout, truths, grid):
    data = synthesize(truths["lumped"], layout, rng=np.random.default_rng(0))
    with pytest.raises(DataError, match="force grid"):
        tune_force_noise(model, layout, data, forces=grid)


def test_no_tension_after_the_warmup_is_refused(model, layout, truths):
    data = synthesize(truths["lumped"], layout, rng=np.random.default_rng(0))
    data.tension[data.time >= 0.5] = np.nan
    with pytest.raises(DataError, match="no tension sample"):
        tune_force_noise(model, layout, data, forces=(1.0, 10.0))


def test_estimate_from_data_reports_the_tuning(model, cfg, layout, truths):
    data = synthesize(truths["lumped"], layout, rng=np.random.default_rng(0))
    lines = []
    res = estimate_from_data(model, data, sensors=cfg.sensors, tune_noise=True,
                             say=lines.append)
    assert res.tuning is not None
    n = len(res.tuning.forces)  # the cost first (n designs of a few seconds), then each step
    assert lines[0].startswith(f"tuning the process noise: {n} designs of 78 states, about ")
    assert len(lines) == 1 + n and all(m.startswith("force ") for m in lines[1:])
    assert res.design.system.noise == res.tuning.noise
    assert res.to_xarray().attrs["process_noise_force"] == res.tuning.noise.force


def test_cli_estimate_with_tuned_and_given_noise(tmp_path, capsys, layout, truths):
    data = synthesize(truths["lumped"], layout, rng=np.random.default_rng(0))
    csv = write_sensor_table(data, tmp_path / "s.csv")
    out = tmp_path / "e.nc"
    base = ["estimate", "--preset", "paper", "--I0", "4", "--data", str(csv), "--out",
            str(out), "--quiet"]
    fig = tmp_path / "nis.png"
    assert main(base + ["--tune-noise", "--tuning-plot", str(fig)]) == 0
    stdout, _ = capsys.readouterr()
    assert "tuned process noise: force 0.1 N/sqrt(Hz)" in stdout and "low end" in stdout
    assert fig.stat().st_size > 10_000
    assert main(base + ["--tuning-plot", str(fig)]) == 2
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and "--tuning-plot needs --tune-noise" in err
    assert main(base + ["--force-noise", "5"]) == 0
    capsys.readouterr()
    import xarray as xr
    with xr.open_dataset(out) as ds:
        assert ds.attrs["process_noise_force"] == 5.0
    assert main(base + ["--force-noise", "5", "--tune-noise"]) == 2
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and "not allowed with" in err
