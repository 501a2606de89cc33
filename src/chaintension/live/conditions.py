"""The alarm set: from each block of estimates and readings, every alarm's value and place.

One :class:`Conditions` per running estimator turns each block into, per alarm, a value and
a position (m along the loop from the head; NaN where the alarm has no place) at every
sample; :class:`chaintension.live.book.AlarmBook` feeds them through the state machine of
:mod:`chaintension.live.alarms`. The alarms and their limits (:func:`alarm_specs`, from the
``[monitor]`` section of the conveyor file):

=======================  ============================================================
``over_tension_warning`` max link tension / breaking force above the warning share
``over_tension``         the same above the alarm share
``slack_chain``          min link tension (N) below ``slack_tension``: the chain can jump
                         the sprocket
``chain_break``          the max tension falls below ``break_drop`` of its value
                         ``alarm_window`` earlier while the measured head and tail
                         encoder speeds differ by more than ``break_speed_difference``
                         (the value is the ratio while the speeds differ, else 1); placed
                         at the least tensioned link
``jam``                  the speed falls by ``jam_speed_fall`` of the nominal speed over
                         ``alarm_window`` while the torque rises by ``jam_torque_rise`` of
                         the rated torque (the value is the speed's fall while the torque
                         rises, else 0); placed at the largest step of tension between
                         neighbouring links away from the sprockets (a stuck scraper
                         carries the step)
``load_imbalance``       ``|T_head - T_tail| / (|T_head| + |T_tail|)`` of the measured
                         torques, judged once the torques exceed 5 % of the rated one
``sensor_fault``         channels flagged by the estimator's fault monitor
                         (:mod:`chaintension.observe.faults`); placed at the first flagged
                         tension sensor
``estimator_degraded``   the mean normalised innovation squared over ``alarm_window``
                         (1 when the observer's model holds) above ``degraded_nis``
=======================  ============================================================

The windowed quantities (the value ``alarm_window`` earlier, the window's mean) run across
block boundaries: the last window of rows is carried from block to block, so the values
do not depend on how the stream is cut into blocks (tested).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import ConveyorConfig
from ..io.sensors import SensorData
from ..observe.design import ObserverDesign
from ..observe.estimator import EstimateResult
from ..observe.filter import innovation_variance
from .alarms import AlarmSpec

__all__ = ["ALARMS", "Conditions", "alarm_specs"]

#: The alarms, in the order they are reported.
ALARMS = ("over_tension_warning", "over_tension", "slack_chain", "chain_break", "jam",
          "load_imbalance", "sensor_fault", "estimator_degraded")


def alarm_specs(cfg: ConveyorConfig) -> dict[str, AlarmSpec]:
    """The alarm set with the limits of ``cfg.monitor``, name -> :class:`AlarmSpec`."""
    m = cfg.monitor
    common = {"on_delay": m.on_delay, "off_delay": m.off_delay, "deadband": m.deadband}
    return {
        "over_tension_warning": AlarmSpec(
            "over_tension_warning", m.over_tension_warning, severity=400, unit="1",
            message="max link tension above the warning share of the breaking force",
            **common),
        "over_tension": AlarmSpec(
            "over_tension", m.over_tension_alarm, severity=800, unit="1",
            message="max link tension above the alarm share of the breaking force", **common),
        "slack_chain": AlarmSpec(
            "slack_chain", m.slack_tension, direction="low", severity=700, unit="N",
            message="slack chain: min link tension below the limit", **common),
        "chain_break": AlarmSpec(
            "chain_break", m.break_drop, direction="low", severity=1000, unit="1",
            message="chain break: tension collapsed and head/tail encoder speeds differ",
            on_delay=0.0, off_delay=m.off_delay, deadband=m.deadband),
        "jam": AlarmSpec(
            "jam", m.jam_speed_fall, severity=900, unit="1",
            message="jam or stall: torque rising while speed falls", **common),
        "load_imbalance": AlarmSpec(
            "load_imbalance", m.imbalance_share, severity=300, unit="1",
            message="load-sharing imbalance between head and tail drives", **common),
        "sensor_fault": AlarmSpec(
            "sensor_fault", 0.5, severity=500, unit="channels",
            message="sensor flagged faulty and dropped from the estimate", on_delay=0.0,
            off_delay=0.0, deadband=0.0),
        "estimator_degraded": AlarmSpec(
            "estimator_degraded", m.degraded_nis, severity=400, unit="1",
            message="innovations outside their predicted band: the estimate is degraded",
            **common),
    }


class _Carry:
    """The last ``w`` rows of per-sample scalars, carried across blocks."""

    def __init__(self, w: int, width: int) -> None:
        self.w = w
        self.rows = np.empty((0, width))

    def extend(self, block: np.ndarray) -> tuple[np.ndarray, int]:
        """``(carried rows + block, number carried)``; keeps the last ``w`` rows."""
        ext = np.vstack([self.rows, block])
        n_old = self.rows.shape[0]
        self.rows = ext[-self.w:]
        return ext, n_old


class Conditions:
    """Every alarm's value and place at each sample of a stream of blocks.

    Parameters
    ----------
    cfg : ConveyorConfig
    design : ObserverDesign
        The running estimator's design (its contact points, its predicted innovation
        variance).
    """

    def __init__(self, cfg: ConveyorConfig, design: ObserverDesign) -> None:
        m = cfg.monitor
        sysm = design.system
        table = sysm.model.table
        self.breaking = cfg.chain.breaking_force
        self.rated = cfg.drive.rated_torque / cfg.chain.strands  # per strand, as the data
        self.nominal = cfg.drive.speed
        self.m = m
        self.position = np.asarray(table.contact_position, dtype=float)
        self.w = max(1, int(round(m.alarm_window * sysm.layout.rate)))
        self.var = innovation_variance(sysm.H, design.gain.P_prior)
        self.y_sigma = sysm.y_sigma
        # an element's force is T_i - T_{i-1}; sprockets carry the drive force, skip them
        keep = np.ones(table.n, dtype=bool)
        keep[sysm.model.sprocket_rows()] = False
        self._step_ok = keep
        self.sensor_position = self.position[np.searchsorted(table.contact_origin,
                                                             sysm.layout.points)] \
            if table.I0 == 1 else np.full(len(sysm.layout.points), math.nan)
        self._carry = _Carry(self.w, 6)

    def evaluate(self, est: EstimateResult, data: SensorData) -> dict[str, tuple]:
        """Values and positions of every alarm at each sample of a block.

        Parameters
        ----------
        est : EstimateResult
            The block's estimate (``b`` samples).
        data : SensorData
            The same block's readings (measured speeds and torques).

        Returns
        -------
        dict
            name -> ``(value (b,), position (b,))``.
        """
        m = self.m
        tension = est.tension
        b = tension.shape[0]
        imax = np.argmax(tension, axis=1)
        imin = np.argmin(tension, axis=1)
        rows = np.arange(b)
        tmax, tmin = tension[rows, imax], tension[rows, imin]
        e2 = (est.residual / self.y_sigma) ** 2 / self.var
        used = est.measured
        nis = np.where(used.any(axis=1), (e2 * used).sum(axis=1) / np.maximum(
            used.sum(axis=1), 1), np.nan)
        speed = data.speed
        torque = np.nan_to_num(data.torque)
        scal = np.column_stack([tmax, torque.sum(axis=1), speed.mean(axis=1), nis,
                                speed[:, 0], speed[:, 1]])
        ext, n_old = self._carry.extend(scal)
        k = np.arange(n_old, n_old + b)
        ago = np.maximum(k - self.w, 0)
        full = k - self.w >= 0
        then = ext[ago]
        now = ext[k]

        out: dict[str, tuple] = {}
        share = tmax / self.breaking
        out["over_tension_warning"] = (share, self.position[imax])
        out["over_tension"] = (share, self.position[imax])
        out["slack_chain"] = (tmin, self.position[imin])

        ratio = np.where(full & (then[:, 0] > 0), now[:, 0] / np.where(
            then[:, 0] > 0, then[:, 0], 1.0), 1.0)
        apart = np.abs(now[:, 4] - now[:, 5]) > m.break_speed_difference
        out["chain_break"] = (np.where(apart, ratio, 1.0), self.position[imin])

        rise = (now[:, 1] - then[:, 1]) / (2 * self.rated)
        fall = (then[:, 2] - now[:, 2]) / self.nominal
        jam = np.where(full & (rise > m.jam_torque_rise), fall, 0.0)
        steps = np.abs(np.diff(tension, axis=1, prepend=tension[:, -1:]))
        steps[:, ~self._step_ok] = 0.0
        out["jam"] = (jam, self.position[np.argmax(steps, axis=1)])

        total = np.abs(torque).sum(axis=1)
        imb = np.where(total > 0.05 * self.rated,
                       np.abs(torque[:, 0] - torque[:, 1]) / np.maximum(total, 1e-300),
                       np.nan)
        out["load_imbalance"] = (imb, np.full(b, math.nan))

        flagged = est.sensor_fault
        n_flag = float(flagged.sum())
        q = self.sensor_position.size
        first = np.flatnonzero(flagged[:q])
        where = float(self.sensor_position[first[0]]) if first.size else math.nan
        out["sensor_fault"] = (np.full(b, n_flag), np.full(b, where))

        csum = np.nancumsum(np.nan_to_num(ext[:, 3]))
        lo = np.maximum(k - self.w, 0)
        mean_nis = (csum[k] - np.where(k - self.w >= 0, csum[lo], 0.0)) / np.minimum(
            k + 1, self.w)
        out["estimator_degraded"] = (np.where(full, mean_nis, np.nan), np.full(b, math.nan))
        return out
