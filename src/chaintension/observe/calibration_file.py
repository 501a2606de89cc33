"""A fitted calibration (:mod:`.calibration`) as a file: netCDF, the project's format.

A calibration costs its virtual runs (minutes); the map it leaves is small (``(8 q + 5) x
n`` numbers). ``chaintension calibrate`` writes it once, ``chaintension estimate --observer
calibrated --calibration FILE`` reuses it. The file says what it was fitted for, and
:meth:`Calibration.check <chaintension.observe.calibration.Calibration.check>` refuses it
for another conveyor (:func:`~chaintension.observe.calibration.calibration_key` of the
configuration), another sensor layout (points, rate) or another observer model (its
contact points):

========================  =================================================================
variable                  what
========================  =================================================================
``weights``               ``(feature, contact_point)``: ``W``, N per feature unit
``sigma``                 ``(contact_point,)``: the band before the record's check, N
``sigma_fit``             ``(contact_point,)``: the in-sample band, N
``check_weights``         ``(check_feature, sensor)``: the held-out-sensor maps (absent:
                          none); ``check_feature`` the features without the state's
                          (``feature`` in a file written before the state features)
``check_rms``             ``(sensor,)``: their RMS over the virtual runs, N
``check_mean_rms``        ``(sensor,)``: the RMS of their moving mean (the sensor check's
                          scale, :mod:`.sensor_check`), N (absent: no sensor check)
``check_long_rms``        ``(sensor,)``: the same over the check's long window, N (absent:
                          the short window alone, as written before it)
``feature_mean``          ``(feature,)``: the features' mean over the virtual runs
``run_sigma``             ``(run, contact_point)``: each virtual run's in-sample band, N
                          (the ``operating-point`` band, :mod:`.calibration_band`; absent
                          in a file written before it)
``run_step``              ``(run, varied)``: each run's step in design units
``step_map``              ``(summary, varied)``: a record's operating summary to its step
``state_mean``            ``(state,)``: the base observer's mean posterior state (with
                          ``base_state``, :mod:`.calibration_base`; absent: no state
                          features)
``state_basis``           ``(state, state_component)``: its leading principal directions
========================  =================================================================

with coordinates ``contact_point`` (full-model numbering), ``sensor_point`` (the layout's
contact points), ``base_point`` (with a lumped base carried to every link: the lumped
model's contact points; absent otherwise) and ``feature`` (names, e.g. ``d_18``,
``d_18-lag20ms``, ``speed_head``, ``1``, ``phase_head_cos1``, ``phase_tail_sin2*load``,
``state_pc1``); and the global attributes ``title`` (``chaintension calibration``),
``config_key``, ``config`` (the TOML it was fitted for), ``rate``, ``plant``, ``base``,
``base_modes`` (-1: nodal), ``base_state``, ``every_link``, ``spread``, ``duration`` (-1:
the configured ramp plus 4 s), ``seed``, ``vary``, ``band``, ``check``, ``runs``,
``phase_harmonics``, ``truth_band_Hz`` (-1: the raw truth), ``feature_lags_s``, ``fit_s``,
``created`` and ``chaintension_version``. A file without ``phase_harmonics`` (written
before the phase features) is read as made without them and against the raw truth, as it
was; one without ``base_modes`` as nodal, one without ``base_state`` as made without state
features, one without ``every_link`` as fitted at the model's own points.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import DataError
from ..io.sensor_table import SPEED_COLUMNS, TORQUE_COLUMNS
from .calibration import FEATURE_LAGS, Calibration
from .calibration_base import StateBasis
from .calibration_runs import CalibrationSettings
from .phase import phase_feature_names

__all__ = ["CALIBRATION_TITLE", "feature_names", "read_calibration", "write_calibration"]

#: The ``title`` attribute of a calibration file.
CALIBRATION_TITLE = "chaintension calibration"


def feature_names(points, harmonics: int = 0, state: int = 0) -> list[str]:
    """The names of the features of a layout with sensors at ``points``, ``harmonics``
    of the pocket phase and ``state`` components of the base observer's state (pure), in
    the order of :func:`~chaintension.observe.calibration.calibration_features` (the state's
    last)."""
    names = [f"d_{int(p)}" for p in points]
    for lag in FEATURE_LAGS:
        names += [f"d_{int(p)}-lag{1000 * lag:g}ms" for p in points]
    phase = phase_feature_names(harmonics) if harmonics else []
    return [*names, *SPEED_COLUMNS, *TORQUE_COLUMNS, "1", *phase,
            *(f"state_pc{i + 1}" for i in range(state))]


def calibration_dataset(cal: Calibration, config_toml: str = "") -> xr.Dataset:
    """The calibration as an :class:`xarray.Dataset` (the file's layout)."""
    s = cal.settings
    data = {
        "weights": (("feature", "contact_point"), cal.weights,
                    {"units": "N per feature unit",
                     "long_name": "correction = features @ weights"}),
        "sigma": (("contact_point",), cal.sigma,
                  {"units": "N", "long_name": f"1-sigma ({s.band} residual)"}),
        "sigma_fit": (("contact_point",), cal.sigma_fit,
                      {"units": "N", "long_name": "1-sigma (in-sample residual)"}),
        "feature_mean": (("feature",), cal.feature_mean,
                         {"long_name": "the features' mean over the virtual runs"}),
    }
    if cal.check_weights is not None:
        data["check_weights"] = (("check_feature", "sensor"), cal.check_weights,
                                 {"long_name": "held-out-sensor maps"})
        data["check_rms"] = (("sensor",), cal.check_rms,
                             {"units": "N", "long_name": "held-out-sensor RMS, virtual runs"})
    if cal.check_mean_rms is not None:
        data["check_mean_rms"] = (("sensor",), cal.check_mean_rms,
                                  {"units": "N", "long_name": "held-out-sensor residual's "
                                   "moving-mean RMS, virtual runs (the sensor check's scale)"})
    if cal.check_long_rms is not None:
        data["check_long_rms"] = (("sensor",), cal.check_long_rms,
                                  {"units": "N", "long_name": "the same over the sensor "
                                   "check's long window, where it judges"})
    if cal.run_sigma is not None:
        data["run_sigma"] = (("run", "contact_point"), cal.run_sigma,
                             {"units": "N", "long_name": "each virtual run's in-sample band"})
        data["run_step"] = (("run", "varied"), cal.run_step,
                            {"long_name": "each run's step, design units"})
        data["step_map"] = (("summary", "varied"), cal.step_map,
                            {"long_name": "operating summary -> step"})
    sb = cal.state_basis
    if sb is not None:
        data["state_mean"] = (("state",), sb.mean,
                              {"long_name": "the base observer's mean posterior state"})
        data["state_basis"] = (("state", "state_component"), sb.basis,
                               {"long_name": "its leading principal directions"})
    coords = {"contact_point": ("contact_point", np.asarray(cal.contact_point, dtype=int)),
              "sensor_point": ("sensor", np.asarray(cal.points, dtype=int)),
              "feature": ("feature", feature_names(cal.points, s.phase_harmonics,
                                                   0 if sb is None else sb.size))}
    if cal.base_points is not None:  # a lumped base carried to every link
        coords["base_point"] = ("base_point", np.asarray(cal.base_points, dtype=int))
    if cal.check_weights is not None:  # the readings' features: no state
        coords["check_feature"] = ("check_feature",
                                   feature_names(cal.points, s.phase_harmonics))
    attrs = {"title": CALIBRATION_TITLE, "config_key": cal.config_key, "config": config_toml,
             "rate": float(cal.rate), "plant": s.plant, "spread": float(s.spread),
             "duration": -1.0 if s.duration is None else float(s.duration), "base": s.base,
             "base_modes": -1 if s.base_modes is None else int(s.base_modes),
             "base_state": int(s.base_state), "every_link": int(s.every_link),
             "seed": int(s.seed), "vary": ",".join(s.vary), "band": s.band,
             "check": int(s.check), "runs": "\n".join(cal.runs),
             "phase_harmonics": int(s.phase_harmonics),
             "truth_band_Hz": -1.0 if s.truth_band is None else float(s.truth_band),
             "feature_lags_s": np.asarray(FEATURE_LAGS, dtype=float),
             "fit_s": float(cal.fit_s), "created": cal.created,
             "chaintension_version": cal.version}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_calibration(cal: Calibration, path: str | os.PathLike, *,
                      config_toml: str = "") -> None:
    """Write a calibration to a netCDF file (the layout of the module docstring).

    Parameters
    ----------
    cal : Calibration
    path : path-like
        Written as is (the CLI writes to a partial name and renames).
    config_toml : str
        The configuration it was fitted for, kept for the reader (not checked: the key is).
    """
    calibration_dataset(cal, config_toml).to_netcdf(Path(path), engine="netcdf4")


def read_calibration(path: str | os.PathLike) -> Calibration:
    """Read a calibration written by :func:`write_calibration`.

    Raises
    ------
    DataError
        A file that is not a chaintension calibration, or one made with other features
        (another version's lags).
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such calibration file")
    try:
        ds = xr.load_dataset(p, engine="netcdf4")
    except (OSError, ValueError) as exc:
        raise DataError(f"{p}: not a netCDF calibration ({exc})") from None
    a = ds.attrs
    if a.get("title") != CALIBRATION_TITLE:
        raise DataError(f"{p}: not a chaintension calibration (title "
                        f"{str(a.get('title', ''))!r})")
    lags = np.atleast_1d(np.asarray(a.get("feature_lags_s", []), dtype=float))
    if lags.shape != (len(FEATURE_LAGS),) or not np.allclose(lags, FEATURE_LAGS):
        raise DataError(f"{p}: made with other features (lags {[float(x) for x in lags]} s, "
                        f"this version uses {list(FEATURE_LAGS)} s): fit it again")
    points = tuple(int(x) for x in ds["sensor_point"].values)
    # a file of a version before the phase features and the truth's band: neither
    harmonics = int(a.get("phase_harmonics", 0))
    band = float(a.get("truth_band_Hz", -1.0))
    sb = (StateBasis(mean=ds["state_mean"].values, basis=ds["state_basis"].values)
          if "state_basis" in ds else None)
    if list(ds["feature"].values) != feature_names(points, harmonics,
                                                   0 if sb is None else sb.size):
        raise DataError(f"{p}: its features do not match its sensors {list(points)}")
    duration = float(a["duration"])
    settings = CalibrationSettings(
        spread=float(a["spread"]), duration=None if duration < 0 else duration,
        plant=str(a["plant"]), seed=int(a["seed"]),
        vary=tuple(v for v in str(a["vary"]).split(",") if v), band=str(a["band"]),
        check=bool(int(a["check"])), base=str(a.get("base", "interpolate")),
        base_modes=None if int(a.get("base_modes", -1)) < 0 else int(a["base_modes"]),
        base_state=int(a.get("base_state", 0)),
        phase_harmonics=harmonics, truth_band=None if band < 0 else band,
        every_link=bool(int(a.get("every_link", 0))))
    has_check = "check_weights" in ds
    return Calibration(
        points=points, rate=float(a["rate"]),
        contact_point=ds["contact_point"].values.astype(int),
        weights=ds["weights"].values, sigma=ds["sigma"].values,
        sigma_fit=ds["sigma_fit"].values,
        check_weights=ds["check_weights"].values if has_check else None,
        check_rms=ds["check_rms"].values if has_check else None,
        check_mean_rms=(ds["check_mean_rms"].values if "check_mean_rms" in ds else None),
        check_long_rms=(ds["check_long_rms"].values if "check_long_rms" in ds else None),
        feature_mean=ds["feature_mean"].values,
        run_sigma=ds["run_sigma"].values if "run_sigma" in ds else None,
        run_step=ds["run_step"].values if "run_sigma" in ds else None,
        step_map=ds["step_map"].values if "run_sigma" in ds else None, state_basis=sb,
        base_points=(ds["base_point"].values.astype(int) if "base_point" in ds.coords
                     else None),
        runs=tuple(r for r in str(a["runs"]).split("\n") if r), settings=settings,
        fit_s=float(a["fit_s"]), config_key=str(a["config_key"]),
        created=str(a["created"]), version=str(a["chaintension_version"]))
