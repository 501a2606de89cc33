"""The truth's band (simulation.band) and judging in it (study.evaluate): closed forms of a
slow wave under a fast one, the edges, the error paths, and rms_error's band against the
raw truth."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from chaintension.errors import DataError
from chaintension.simulation.band import TRUTH_BAND, above_band, band_limited
from chaintension.study.evaluate import rms_error

RATE = 1000.0


def _signal(seconds=4.0, slow=3.0, fast=150.0, a_fast=500.0):
    t = np.arange(int(seconds * RATE)) / RATE
    smooth = 6e4 + 2e3 * np.sin(2 * np.pi * slow * t)
    return t, smooth, smooth + a_fast * np.sin(2 * np.pi * fast * t)


def test_a_slow_wave_passes_and_a_fast_one_is_removed_without_delay():
    t, smooth, x = _signal()
    y = band_limited(x, RATE)
    inner = slice(200, -200)  # the edges' padding settles in a few cycles of the band
    # 3 Hz is far below 20 Hz: passed with no phase (zero-phase) and < 0.1 % gain error
    np.testing.assert_allclose(y[inner], smooth[inner], atol=0.002 * 2e3 + 0.01 * 500)
    np.testing.assert_allclose(np.abs(above_band(x, RATE)[inner]).max(), 500.0, rtol=0.02)


def test_the_cut_off_is_where_the_zero_phase_pair_halves_the_power():
    t = np.arange(8000) / RATE
    x = np.sin(2 * np.pi * TRUTH_BAND * t)
    y = band_limited(x, RATE)[1000:-1000]
    # forward and backward: |H|^2 of the Butterworth, 1/2 at the cut-off
    np.testing.assert_allclose(np.sqrt(2) * np.sqrt(np.mean(y**2)), 0.5, rtol=0.02)


def test_columns_are_filtered_alike_and_none_or_nyquist_is_the_raw_signal():
    _, _, x = _signal()
    two = band_limited(np.column_stack([x, 2 * x]), RATE)
    np.testing.assert_allclose(two[:, 1], 2 * two[:, 0])
    np.testing.assert_array_equal(band_limited(x, RATE, None), x)
    np.testing.assert_array_equal(band_limited(x, 30.0, 20.0), x)  # 20 Hz above Nyquist
    assert not np.any(above_band(x, RATE, None))


@pytest.mark.parametrize("rate, band, n, match", [
    (0.0, 20.0, 100, "sample rate"), (np.nan, 20.0, 100, "sample rate"),
    (RATE, -1.0, 100, "band = -1"), (RATE, np.nan, 100, "band = nan"),
    (RATE, 20.0, 10, "too few"),
])
def test_bad_rate_band_or_length_is_refused(rate, band, n, match):
    with pytest.raises(DataError, match=match):
        band_limited(np.ones(n), rate, band)


def _datasets(est_values, truth_values, t, std=None):
    cp = np.arange(truth_values.shape[1])
    truth = xr.Dataset({"tension": (("time", "contact_point"), truth_values)},
                       coords={"time": t, "contact_point": cp})
    est = xr.Dataset({"tension": (("time", "contact_point"), est_values)},
                     coords={"time": t, "contact_point": cp})
    if std is not None:
        est["tension_std"] = (("time", "contact_point"), np.full_like(est_values, std))
    return est, truth


def test_rms_error_judges_in_the_band_and_reports_what_lies_above():
    t, smooth, x = _signal()
    est, truth = _datasets(smooth[:, None].repeat(2, 1), x[:, None].repeat(2, 1), t, std=100.0)
    e = rms_error(est, truth, window=(1.0, 3.0))
    assert e.band == TRUTH_BAND
    assert e.rms_relative < 1e-4  # the smooth estimate is right in the band
    np.testing.assert_allclose(e.above_band_peak, 500.0, rtol=0.02)
    assert e.coverage_2sigma == 1.0
    # the raw truth's 500 N sine lies within 2 sigma = 200 N a quarter of the time or so
    assert 0.2 < e.coverage_raw < 0.35
    raw = rms_error(est, truth, window=(1.0, 3.0), band=None)
    np.testing.assert_allclose(raw.rms_overall, 500.0 / np.sqrt(2), rtol=0.01)
    assert raw.band is None and raw.above_band_peak is None
    d = e.as_dict()
    assert d["truth_band_Hz"] == TRUTH_BAND and d["above_band_peak_point"] in (0, 1)


def test_rms_error_filters_only_around_the_window_with_the_same_result():
    t, smooth, x = _signal(seconds=20.0)
    est, truth = _datasets(smooth[:, None], x[:, None], t)
    near = rms_error(est, truth, window=(10.0, 11.0))
    whole = band_limited(x, RATE)
    sel = (t >= 10.0) & (t <= 11.0)
    ref = np.sqrt(np.mean((smooth[sel] - whole[sel]) ** 2))
    np.testing.assert_allclose(near.rms_overall, ref, atol=0.5)
