"""Property tests (hypothesis) of the sensor-table readers and writers: tables round-trip
unchanged through CSV and Parquet, and any malformed table gives either a valid
``SensorData`` or one ``DataError`` line, never another exception."""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chaintension.errors import DataError, DataWarning
from chaintension.io.sensors import (
    SensorData,
    read_sensor_table,
    sensor_data_from_frame,
    write_sensor_table,
)

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

cell = st.one_of(st.floats(min_value=-1e7, max_value=1e7, allow_nan=False, width=64),
                 st.just(float("nan")))


@st.composite
def sensor_data(draw) -> SensorData:
    n = draw(st.integers(2, 30))
    q = draw(st.integers(1, 5))
    points = np.array(sorted(draw(st.sets(st.integers(0, 500), min_size=q, max_size=q))))
    dt = draw(st.sampled_from([1e-3, 2e-3, 5e-4, 0.01]))
    steps = np.array(draw(st.lists(st.integers(1, 3), min_size=n - 1, max_size=n - 1)))
    steps[draw(st.integers(0, n - 2))] = 1  # the grid's step occurs (absent rows elsewhere)
    t0 = draw(st.floats(0, 100, allow_nan=False))
    time = t0 + dt * np.concatenate([[0], np.cumsum(steps)])

    def arr(cols):
        return np.array(draw(st.lists(st.lists(cell, min_size=cols, max_size=cols),
                                      min_size=n, max_size=n)), dtype=float)

    torque = arr(2)
    torque[0] = draw(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=2, max_size=2))
    angle = arr(2) if draw(st.booleans()) else None  # the optional angle columns
    return SensorData(time=time, points=points, tension=arr(q), speed=arr(2), torque=torque,
                      angle=angle)


def _same(a: SensorData, b: SensorData) -> None:
    np.testing.assert_array_equal(a.points, b.points)
    for f in ("time", "tension", "speed", "torque"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert (a.angle is None) == (b.angle is None)
    if a.angle is not None:
        np.testing.assert_array_equal(a.angle, b.angle, err_msg="angle")


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
@SETTINGS
@given(data=sensor_data())
def test_tables_round_trip_unchanged(suffix, data):
    with tempfile.TemporaryDirectory() as d:
        back = read_sensor_table(write_sensor_table(data, Path(d) / f"s{suffix}"))
    _same(data, back)


def _one_line(exc: DataError) -> None:
    text = str(exc)
    assert text and "\n" not in text
    assert "np.float64" not in text and "np.int64" not in text


def _read_or_refuse(path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        try:
            out = read_sensor_table(path)
        except DataError as exc:
            _one_line(exc)
            return
    assert isinstance(out, SensorData)
    assert out.tension.shape == (out.time.size, out.points.size)
    assert np.all(np.diff(out.time) > 0)


_EDITS = st.lists(st.tuples(st.sampled_from(["delete", "insert", "replace", "truncate"]),
                            st.floats(0, 1), st.sampled_from(list(",;.\n\r\t e-+x0123456789"))
                            | st.characters(codec="utf-8")),
                  min_size=1, max_size=6)


@SETTINGS
@given(data=sensor_data(), edits=_EDITS)
def test_malformed_csv_is_refused_in_one_line_or_read(data, edits):
    with tempfile.TemporaryDirectory() as d:
        p = write_sensor_table(data, Path(d) / "s.csv")
        text = p.read_text()
        for kind, where, ch in edits:
            i = int(where * len(text))
            if kind == "delete":
                text = text[:i] + text[i + 1:]
            elif kind == "insert":
                text = text[:i] + ch + text[i:]
            elif kind == "replace":
                text = text[:i] + ch + text[i + 1:]
            else:
                text = text[:i]
        p.write_text(text, encoding="utf-8")
        _read_or_refuse(p)


_COLUMN = st.sampled_from(["time", "tension_0", "tension_7", "tenson_7", "speed_head",
                           "speed_tail", "torque_head", "torque_tail", "angle_head",
                           "angle_tail", "angel_tail", "Unnamed: 0", "x", ""])
_VALUES = st.sampled_from(["float", "int", "bool", "str", "datetime", "timedelta", "nan",
                           "inf", "huge", "object"])


@SETTINGS
@given(cols=st.lists(st.tuples(_COLUMN, _VALUES), min_size=1, max_size=9),
       rows=st.integers(0, 12), seed=st.integers(0, 2**16))
def test_random_frames_give_sensor_data_or_one_data_error(cols, rows, seed):
    rng = np.random.default_rng(seed)
    frame = {}
    for name, kind in cols:
        if kind == "float":
            v = np.cumsum(rng.random(rows)) if name == "time" else rng.normal(size=rows)
        elif kind == "int":
            v = np.arange(rows)
        elif kind == "bool":
            v = rng.random(rows) > 0.5
        elif kind == "str":
            v = rng.choice(["1.5", "", "x", "1,5", " 2 "], size=rows)
        elif kind == "datetime":
            v = pd.Timestamp("2026-01-01") + pd.to_timedelta(np.arange(rows), unit="ms")
        elif kind == "timedelta":
            v = pd.to_timedelta(np.arange(rows) * 1000, unit="us")
        elif kind == "nan":
            v = np.full(rows, np.nan)
        elif kind == "inf":
            v = np.where(rng.random(rows) > 0.5, np.inf, 1.0)
        elif kind == "huge":
            v = np.where(rng.random(rows) > 0.5, 1e300, -1e300)
        else:
            v = np.array([None, 1.0, "a", 2] * rows, dtype=object)[:rows]
        frame[name] = v
    df = pd.DataFrame(frame)
    try:
        out = sensor_data_from_frame(df)
    except DataError as exc:
        _one_line(exc)
        return
    assert isinstance(out, SensorData)


@SETTINGS
@given(data=sensor_data(), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)),
                                          min_size=1, max_size=8))
def test_corrupt_parquet_is_refused_in_one_line_or_read(data, flips):
    with tempfile.TemporaryDirectory() as d:
        p = write_sensor_table(data, Path(d) / "s.parquet")
        raw = bytearray(p.read_bytes())
        for where, byte in flips:
            raw[int(where * (len(raw) - 1))] = byte
        p.write_bytes(bytes(raw))
        _read_or_refuse(p)
