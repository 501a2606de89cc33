"""Wrong data is never estimated without a word: the sensor-table readers (separators,
cut-off and ragged lines, Parquet dtypes, column names) and the readings checked against
the configured conveyor (``chaintension.io.plausibility``), each case of issue 16."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from chaintension.cli import main
from chaintension.config import load_preset
from chaintension.errors import DataError, DataWarning
from chaintension.io.plausibility import check_readings, reading_limits, screen_readings
from chaintension.io.sensors import read_sensor_table, sensor_data_from_frame


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """1.2 s of the paper preset as a sensor table (CSV) and its frame."""
    folder = tmp_path_factory.mktemp("rec")
    assert main(["simulate", "--preset", "paper", "--duration", "1.2", "--quiet", "--out",
                 str(folder / "run.nc")]) == 0
    assert main(["sensors", str(folder / "run.nc"), "--out", str(folder / "s.csv")]) == 0
    return folder / "s.csv", pd.read_csv(folder / "s.csv")


def data_of(frame):
    return sensor_data_from_frame(frame, source="t")


def check(frame, cfg, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        data, notes = check_readings(data_of(frame), cfg, **kw)
    assert [str(w.message) for w in caught] == notes
    return data, notes


# ------------------------------------------------------------------ checked on the conveyor
def test_a_healthy_record_passes_silently(record, cfg):
    _, frame = record
    data, notes = check(frame, cfg)
    assert notes == []
    np.testing.assert_array_equal(data.tension, data_of(frame).tension)


def test_a_tension_column_in_kn_is_refused_by_name(record, cfg):
    frame = record[1].copy()
    frame["tension_18"] /= 1000
    with pytest.raises(DataError, match=r"tension_18: median reading 4\d\.\d+ N.*in kN, not N"):
        check(frame, cfg)
    _, notes = check(frame, cfg, strict=False)  # the override: a loud warning instead
    assert any("tension_18" in n and "kN" in n for n in notes)


def test_a_file_from_another_conveyor_is_refused(record, cfg):
    frame = record[1].copy()
    for c in frame:
        if c.startswith("tension"):
            frame[c] *= 6  # a 300 kN face's readings on the paper's 50 kN one
    with pytest.raises(DataError, match=r"tension_0: .*another conveyor.*and 7 more channels"):
        check(frame, cfg)
    with pytest.raises(DataError, match=r"'face-300'.*another conveyor"):
        check(record[1], load_preset("face-300"))


@pytest.mark.parametrize("scale, match", [
    (None, r"torque_head: 1201 of 1201 readings beyond physics .*not usable; check its "
           "units"),
    (1000.0, r"torque_head: 1200 of 1201 readings beyond physics .*not usable"),
    (1e-3, r"torque_head: median reading \d\.\d+ N m per strand, .*in kN m, not N m"),
    (-1.0, r"torque_head: median reading -\d+\.?\d* N m per strand, the steady torque is "
           r"\d+\.?\d* N m: the sign is reversed"),
])
def test_absurd_torques_are_refused(record, cfg, scale, match):
    frame = record[1].copy()
    frame["torque_head"] = 1e12 if scale is None else frame["torque_head"] * scale
    with pytest.raises(DataError, match=match):
        check(frame, cfg)


def test_one_corrupt_cell_is_missing_and_named(record, cfg):
    frame = record[1].copy()
    frame.loc[57, "tension_36"] = 1e300
    frame.loc[99, "torque_tail"] = -1e300
    data, notes = check(frame, cfg)
    assert any(n.startswith("tension_36: 1 of 1201 readings beyond physics (first 1e+300 N "
                            "at data row 58") for n in notes), notes
    assert any(n.startswith("torque_tail: 1 of 1201") for n in notes), notes
    assert np.isnan(data.tension[57, 2]) and np.isnan(data.torque[99, 1])
    assert np.isfinite(data.tension).sum() == data.tension.size - 1


def test_screening_a_block_numbers_rows_from_its_start(record, cfg):
    frame = record[1].copy()
    frame.loc[5, "speed_tail"] = 1e9
    data = data_of(frame)
    lim = reading_limits(cfg, data.points)
    screened, notes = screen_readings(data, lim, first_row=1000)
    assert "data row 1006" in notes[0] and np.isnan(screened.speed[5, 1])
    assert not np.isnan(data.speed[5, 1])  # the input is left alone


@pytest.mark.parametrize("scale", [1000.0])
def test_time_in_ms_or_as_sample_number_is_refused_before_any_design(record, cfg, scale):
    frame = record[1].copy()
    frame["time"] *= scale
    with pytest.raises(DataError, match=r"time step 1 s is 1000x .*milliseconds, or a sample "
                                        "number"):
        check(frame, cfg)
    frame["time"] = np.arange(len(frame))
    with pytest.raises(DataError, match=r"milliseconds, or a sample number"):
        check(frame, cfg)
    frame["time"] = np.arange(len(frame)) * 0.2  # 5 Hz for a 1 kHz configuration
    with pytest.raises(DataError, match=r"far from the configured sensors.rate = 1000 Hz"):
        check(frame, cfg)


def test_another_rate_is_said(record, cfg):
    _, notes = check(record[1].iloc[::2], cfg)
    assert notes == ["the record is sampled at 500 Hz, the configuration says 1000 Hz "
                     "(sensors.rate): the observer is designed for the record's 500 Hz"]


def test_a_few_rows_are_refused_and_a_short_record_is_said(record, cfg):
    with pytest.raises(DataError, match="the record has 4 samples: too few"):
        check(record[1].iloc[:4], cfg)
    _, notes = check(record[1].iloc[:300], cfg)
    assert "the record is 0.299 s long: the estimate's first part is the filter settling, " \
           "not the chain" in notes


# ------------------------------------------------------------------ the readers
def test_a_cut_off_last_line_is_dropped_with_a_warning(record, tmp_path):
    path, frame = record
    text = path.read_text()
    cut = tmp_path / "cut.csv"
    cut.write_text(text[:-7])  # the last number cut short, no line end
    with pytest.warns(DataWarning, match="the last line has no line end .*dropped"):
        data = read_sensor_table(cut)
    assert data.time.size == len(frame) - 1


def test_a_ragged_row_is_refused_with_its_line(record, tmp_path):
    path, _ = record
    lines = path.read_text().splitlines(keepends=True)
    lines[57] = ",".join(lines[57].split(",")[:-2]) + "\n"
    bad = tmp_path / "ragged.csv"
    bad.write_text("".join(lines))
    with pytest.raises(DataError, match=r"line 58 has 11 fields, the header 13"):
        read_sensor_table(bad)


def test_semicolon_and_decimal_comma_csv_is_read(record, tmp_path):
    path, frame = record
    eu = tmp_path / "eu.csv"
    frame.to_csv(eu, sep=";", decimal=",", index=False)
    tab = tmp_path / "tab.csv"
    frame.to_csv(tab, sep="\t", index=False)
    ref = read_sensor_table(path)
    for p in (eu, tab):
        d = read_sensor_table(p)
        np.testing.assert_array_equal(d.tension, ref.tension)
        np.testing.assert_array_equal(d.time, ref.time)


def test_parquet_datetime_and_duration_time_are_seconds(record, tmp_path):
    path, frame = record
    ref = read_sensor_table(path)
    for kind in ("datetime", "timedelta", "datetime_tz"):
        f = frame.copy()
        td = pd.to_timedelta(np.round(f["time"] * 1e6), unit="us")
        f["time"] = {"datetime": pd.Timestamp("2026-12-15 08:00") + td,
                     "timedelta": td,
                     "datetime_tz": pd.Timestamp("2026-12-15 08:00", tz="UTC") + td}[kind]
        f.to_parquet(tmp_path / f"{kind}.parquet", index=False)
        d = read_sensor_table(tmp_path / f"{kind}.parquet")
        np.testing.assert_allclose(d.time, ref.time - ref.time[0], atol=1e-9)


def test_parquet_bool_torque_is_refused(record, tmp_path):
    f = record[1].copy()
    f["torque_head"] = f["torque_head"] > 0
    f.to_parquet(tmp_path / "b.parquet", index=False)
    with pytest.raises(DataError, match="column 'torque_head' holds true/false values"):
        read_sensor_table(tmp_path / "b.parquet")


@pytest.mark.parametrize("name, hint", [
    ("tenson_37", "did you mean 'tension_37'?"),
    ("Tension37", "did you mean 'tension_37'?"),
    ("speed_hed", "did you mean 'speed_head'?"),
    ("Unnamed: 0", "looks like a row index"),
])
def test_unknown_columns_get_a_useful_hint(record, name, hint):
    f = record[1].copy()
    f.insert(1, name, 1.0)
    with pytest.raises(DataError, match=rf"{hint}".replace("?", r"\?").replace("(", r"\(")):
        data_of(f)


# ------------------------------------------------------------------ end to end
def test_cli_refuses_bad_readings_in_one_line_and_estimates_a_corrupt_cell(record, tmp_path,
                                                                          capsys):
    path, frame = record
    f = frame.copy()
    f["time"] *= 1000
    f.to_csv(tmp_path / "ms.csv", index=False)
    rc = main(["estimate", "--preset", "paper", "--data", str(tmp_path / "ms.csv"),
               "--out", str(tmp_path / "e.nc"), "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and "milliseconds" in err, err
    assert "RuntimeWarning" not in err and not (tmp_path / "e.nc").exists()

    f = frame.copy()
    f.loc[57, "tension_36"] = 1e300
    f.to_csv(tmp_path / "c.csv", index=False)
    rc = main(["estimate", "--preset", "paper", "--data", str(tmp_path / "c.csv"),
               "--out", str(tmp_path / "e.nc"), "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "chaintension: warning: tension_36: 1 of 1201 readings beyond physics" in err
    import xarray as xr

    with xr.open_dataset(tmp_path / "e.nc") as ds:
        t = ds["tension"].values
    cfg = load_preset("paper")
    assert np.isfinite(t).all() and np.abs(t).max() < cfg.chain.breaking_force


# ------------------------------------------------------------------ from Python
def test_estimate_from_data_checks_readings_as_the_cli_does(record, full):
    """The library entry point refuses what the command line refuses, in the same words."""
    from chaintension.observe.pipeline import estimate_from_data

    frame = record[1].copy()
    frame["tension_18"] /= 1000
    with pytest.raises(DataError, match=r"tension_18: median reading .*in kN, not N.*"
                                        r"reading_check='warn'"):
        estimate_from_data(full, data_of(frame))
    with pytest.raises(DataError, match="milliseconds"):
        f = record[1].copy()
        f["time"] *= 1000
        estimate_from_data(full, data_of(f))
    with pytest.warns(DataWarning, match="tension_18: median reading"):  # the override
        res = estimate_from_data(full, data_of(frame), reading_check="warn")
    assert np.isfinite(res.tension).all()


def test_estimate_from_data_screens_a_corrupt_cell(record, full, cfg):
    from chaintension.observe.pipeline import estimate_from_data

    frame = record[1].copy()
    frame.loc[57, "tension_36"] = 1e300
    with pytest.warns(DataWarning, match="tension_36: 1 of 1201 readings beyond physics"):
        res = estimate_from_data(full, data_of(frame))
    assert np.isfinite(res.tension).all()
    assert np.abs(res.tension).max() < cfg.chain.breaking_force


def test_checked_record_modes_and_their_errors(record, full):
    from chaintension.model.chain import ChainModel
    from chaintension.observe.pipeline import READING_CHECKS, checked_record

    data = data_of(record[1])
    assert READING_CHECKS == ("strict", "warn", "off")
    assert checked_record(full, data, reading_check="off") is data
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)  # a healthy record: not a word
        checked = checked_record(full, data)
    np.testing.assert_array_equal(checked.tension, data.tension)
    with pytest.raises(DataError, match=r"reading_check = 'loose': expected one of strict, "
                                        r"warn, off"):
        checked_record(full, data, reading_check="loose")
    bare = ChainModel(table=full.table, drive=full.drive, config=None)
    with pytest.raises(DataError, match="no configuration to check the readings against"):
        checked_record(bare, data)
    assert checked_record(bare, data, reading_check="off") is data


# ------------------------------------------------------------------ synthesis in blocks
@pytest.mark.parametrize("rate", [1000.0, 700.0])
def test_synthesis_in_blocks_equals_the_whole_and_is_reproducible(full, cfg, rate):
    from chaintension.io.sensors import layout_from_config, synthesize, synthesize_blocks
    from chaintension.simulation.run import simulate

    truth = simulate(full, duration=0.05, plant="linear", solver="exact").to_xarray()
    layout = layout_from_config(cfg, rate=rate)
    whole = synthesize(truth, layout, rng=np.random.default_rng(3), torque_noise=0.01,
                       drop=0.2)
    parts = list(synthesize_blocks(truth, layout, rng=np.random.default_rng(3),
                                   torque_noise=0.01, drop=0.2, block=7))
    assert len(parts) == -(-whole.time.size // 7)
    for f in ("time", "tension", "speed", "torque"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, f) for p in parts]),
                                      getattr(whole, f))
    assert np.isnan(whole.tension).any() and not np.isnan(whole.torque).any()
    again = synthesize(truth, layout)  # the default generator: the same draw every time
    np.testing.assert_array_equal(again.tension, synthesize(truth, layout).tension)
    with pytest.raises(DataError, match=r"drop = 1: expected a fraction in \[0, 1\)"):
        synthesize(truth, layout, drop=1.0)
