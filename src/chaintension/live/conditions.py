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
``chain_break``          the largest measured tension (the sensors, not the estimate:
                         after a break the chain no longer obeys the observer's model)
                         falls below ``break_drop`` of its value
                         ``alarm_window`` earlier, and below the pretension (a closed
                         loop's largest tension is at least its mean), while the measured
                         head and tail encoder speeds have differed by more than
                         ``break_speed_difference`` within that window (the value is the
                         ratio while they have, else 1); placed where the tension fell
                         most over the window when it is raised
``jam``                  the speed falls by ``jam_speed_fall`` of the nominal speed over
                         ``alarm_window`` while the torque rises by ``jam_torque_rise`` of
                         the rated torque (the value is the speed's fall while the torque
                         rises, else 0; the drives' sum and the encoders' mean as read);
                         placed in the stretch between neighbouring tension sensors that
                         took up the most added resistance (below), at its middle
``coal_heap``            a strand's estimated resistance multiplier (pocket mean) risen by
                         ``heap_resistance_rise`` within ``heap_window`` while the drives'
                         summed torque (pocket mean) rose by ``heap_torque_rise`` of the
                         rated torque (the drives took the load up) and no jam held for
                         ``on_delay`` within ``heap_window`` (a load step: the drives
                         pull harder and the tension's slope along the strand is
                         steeper); placed like the jam, over ``heap_window``
``pretension_low``       the estimated pretension (N), a least-squares line over the last
                         ``pretension_window`` carried ``pretension_horizon`` s ahead, as a
                         share of the running pretension (learned, below), below
                         ``pretension_low``: the take-up is losing pressure and will leave
                         its band (a slow loss is seen before the chain goes slack); not
                         judged within ``pretension_window`` of a jam or a heap, nor while
                         the estimate's resistance moved by ``heap_resistance_rise`` over
                         that window (the estimate absorbs a standing jam by ramping its
                         resistance and its pretension together)
``pretension_high``      the same above ``pretension_high``
``load_imbalance``       ``|T_head - T_tail| / (|T_head| + |T_tail|)`` of the measured
                         torques (pocket means), judged once the torques exceed 5 % of the
                         rated one (never with one driven sprocket)
``sensor_fault``         channels flagged by the estimator's fault monitor
                         (:mod:`chaintension.observe.faults`); placed at the first flagged
                         tension sensor
``estimator_degraded``   the mean normalised innovation squared over ``alarm_window``
                         (1 when the observer's model holds) above ``degraded_nis``
=======================  ============================================================

Pocket means: the polygon action of the sprockets is periodic in their angle (``2 pi /
z``), so the drives' torques, the encoders and the estimate's strand resistances are
averaged over the last pocket of rotation (:class:`_PocketMean`) where a change of their
level is judged; on the paper preset the prototype's torques ripple by 70 % of the rated
torque at 2.8 Hz and their difference put the load sharing at 0.52 in healthy running. The
jam and the break are judged on the readings as they come, to be seen within tens of ms:
the two drives' ripples are partly in antiphase, so their sum ripples by 7 % of the rated
torques (1 sigma), against the jam's rise of 50 % together with a fall of the speed.

Arming: ``coal_heap``, ``load_imbalance`` and the pretension band judge a change from the
running state, so they arm once the encoders (pocket mean) have run above
``running_speed`` times the nominal speed for ``settle_time`` s: the start-up ramp and the
estimate's own convergence from its initial state (the prototype's return-strand
resistance estimate takes some 5 s to settle from 0.7 to 2.2 on the paper preset) are no
events. The band's reference is the estimate's mean pretension over the first
``pretension_window`` once armed, not the configured value: the configured value is the
rest pretension, and the running chain's mean tension differs from it (the prototype on the
paper preset: 1.20 times it in running with a healthy take-up, the estimate 1.22), while
the take-up losing pressure is a change from the level it held in running. A take-up set
wrong from the start is therefore not this alarm's to see.

Where resistance was added: the force balance of each stretch of chain between two
neighbouring tension sensors. Element ``i`` carries ``T_i - T_{i-1} = W_i - F_i`` in
running (``W`` its trough resistance, ``F`` a drive's force ``M / R`` on a sprocket), so
over ``alarm_window`` the resistance added to the stretch from sensor ``a`` to sensor
``b`` is ``dW = d(T_b - T_a) + dF`` (the drives' force changes of the sprockets inside
it), with the estimate's tension at the sensors and the measured torques. A stuck
scraper or a heap is in the stretch with the largest ``dW``; the observer's model, whose
resistance is uniform along each strand, spreads such a step between the sensors, so its
estimate cannot place it closer than the stretch (the error is at most half the sensor
spacing; measured in ``benchmarks/live_scenarios.py``).

The windowed quantities (the value ``alarm_window`` earlier, the window's mean) run across
block boundaries: the last window of rows is carried from block to block, so the values
do not depend on how the stream is cut into blocks (tested).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import ConveyorConfig
from ..io.sensor_table import SensorData
from ..observe.design import ObserverDesign
from ..observe.estimator import EstimateResult
from ..observe.filter import innovation_variance
from .alarms import AlarmSpec

__all__ = ["ALARMS", "Conditions", "alarm_specs"]

#: The alarms, in the order they are reported.
ALARMS = ("over_tension_warning", "over_tension", "slack_chain", "chain_break", "jam",
          "coal_heap", "pretension_low", "pretension_high", "load_imbalance", "sensor_fault",
          "estimator_degraded")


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
            on_delay=0.0, off_delay=m.off_delay, deadband=m.deadband, track_worst=False),
        "jam": AlarmSpec(
            "jam", m.jam_speed_fall, severity=900, unit="1",
            message="jam or stall: torque rising while speed falls", **common),
        "coal_heap": AlarmSpec(
            "coal_heap", m.heap_resistance_rise, severity=600, unit="1",
            message="coal heap: a strand's resistance stepped up", **common),
        "pretension_low": AlarmSpec(
            "pretension_low", m.pretension_low, direction="low", severity=600, unit="1",
            message="pretension (with its trend) below the band: the take-up is losing "
                    "pressure", **common),
        "pretension_high": AlarmSpec(
            "pretension_high", m.pretension_high, severity=400, unit="1",
            message="pretension (with its trend) above the band", **common),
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


class _Ring:
    """The last ``w`` rows of a ``(b, n)`` stream, to look ``w`` rows back without copying
    the window every block."""

    def __init__(self, w: int) -> None:
        self.w = w
        self.buf: np.ndarray | None = None
        self.seen = 0

    def ago(self, block: np.ndarray) -> np.ndarray:
        """Row ``k - w`` of the stream for each row ``k`` of ``block`` (the stream's first
        row where ``k < w``); then takes ``block`` in."""
        b, w = block.shape[0], self.w
        if self.buf is None:
            self.buf = np.repeat(block[:1], w, axis=0)
        k = self.seen + np.arange(b)
        src = np.maximum(k - w, 0)
        out = np.empty_like(block)
        old = src < self.seen
        out[old] = self.buf[src[old] % w]
        out[~old] = block[src[~old] - self.seen]
        self.buf[k % w] = block if b <= w else self.buf[k % w]
        if b > w:
            self.buf[k[-w:] % w] = block[-w:]
        self.seen += b
        return out


class _PocketMean:
    """The mean of per-sample scalars over the last pocket of sprocket rotation.

    The polygon action of a sprocket with ``z`` pockets is periodic in its angle with the
    period ``2 pi / z``, so a mean over that much rotation (the angle integrated from the
    measured speed) removes it, whatever the speed; on the paper preset (7 pockets) the
    prototype's drive torques ripple by 3 to 4 kN m (70 % of the rated torque) and its
    encoders by 0.4 % of the nominal speed at 2.8 Hz, which moved the load sharing, the
    jam's speed fall and the strands' estimated resistance beyond their limits in healthy
    running. The window holds the samples whose angle is within one pocket of the
    current one (so the period is removed up to one sample of rotation), at most ``cap``
    samples (a slow or stopped sprocket). Each mean is summed over its own window, so it
    does not depend on how the stream is cut into blocks.
    """

    def __init__(self, period: float, dt: float, cap: int, width: int) -> None:
        self.period, self.dt, self.cap = period, dt, max(1, cap)
        self.rows = np.empty((0, width + 1))  # values times rotation, and rotation
        self.angle = np.empty(0)

    def mean(self, values: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """``values`` (b, c) averaged over the last pocket; ``speed`` (b,), rad/s."""
        b = values.shape[0]
        turn = np.abs(np.nan_to_num(speed)) * self.dt  # each sample's rotation, rad
        last = self.angle[-1] if self.angle.size else 0.0
        ang = last + np.cumsum(turn)
        a_ext = np.concatenate([self.angle, ang])
        # weighted by each sample's rotation: a mean over the angle, not over time (a
        # speed varying within the pocket would weight the ripple's phases unequally)
        v_ext = np.vstack([self.rows, np.column_stack([values * turn[:, None], turn])])
        k = self.angle.size + np.arange(b)
        first = np.searchsorted(a_ext, a_ext[k] - self.period, side="right")
        first = np.maximum(first, k - self.cap + 1)
        # every window's sum in one call (a loop of one sum per sample was a third of the
        # alarms' time on face-300): reduceat sums the rows first[i] .. k[i] for the even
        # entries of the interleaved edges (the odd ones, between two windows, are thrown
        # away), row after row as sum(axis=0) adds them, so the numbers are the same; a
        # zero row after the last keeps the edge k[-1] + 1 inside the array
        edges = np.empty(2 * b, dtype=np.intp)
        edges[0::2], edges[1::2] = first, k + 1
        padded = np.vstack([v_ext, np.zeros((1, v_ext.shape[1]))])
        s = np.add.reduceat(padded, edges, axis=0)[0::2] if b else np.empty((0, 1))
        rot = s[:, -1]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = s[:, :-1] / rot[:, None]
        # a stopped sprocket (no rotation in the window): the mean over time
        out = np.where((rot > 0)[:, None], out, values)
        self.angle, self.rows = a_ext[-self.cap:], v_ext[-self.cap:]
        return out


class _Running:
    """Seconds a condition has held, at each sample of a stream of blocks (-inf where it
    does not). With ``start``, the stream's start counts as its start (the conveyor's
    running: the estimate converges from its initial state), else it held before."""

    def __init__(self, start: bool = True) -> None:
        self.start = start
        self.last_out = None

    def seconds(self, time: np.ndarray, running: np.ndarray, dt: float) -> np.ndarray:
        if time.size == 0:
            return np.empty(0)
        if self.last_out is None:
            self.last_out = float(time[0]) - dt if self.start else -math.inf
        out = np.maximum.accumulate(np.concatenate([[self.last_out],
                                                    np.where(running, -np.inf, time)]))[1:]
        self.last_out = float(out[-1])
        return np.where(running, time - out - dt, -np.inf)


class _Trend:
    """Least-squares line through the last ``w`` samples of a uniformly sampled scalar,
    at every sample of a stream of blocks: its value at the sample and its slope per
    sample (NaN until ``w`` samples were seen). Running sums over the carried window, so
    ``O(b + w)`` per block."""

    def __init__(self, w: int) -> None:
        self.w = max(2, w)
        self.rows = np.empty(0)
        self.seen = 0

    def fit(self, block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, b = self.w, block.size
        ext = np.concatenate([self.rows, block])
        n_old = self.rows.size
        j = np.arange(ext.size, dtype=float)
        c0 = np.concatenate([[0.0], np.cumsum(ext)])
        c1 = np.concatenate([[0.0], np.cumsum(j * ext)])
        end = np.arange(n_old, n_old + b) + 1  # window [end - w, end)
        start = np.maximum(end - w, 0)
        n = (end - start).astype(float)
        sy, sjy = c0[end] - c0[start], c1[end] - c1[start]
        sj = (start + end - 1) * n / 2
        sjj = ((end - 1) * end * (2 * end - 1) - (start - 1) * start * (2 * start - 1)) / 6
        den = n * sjj - sj**2
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = (n * sjy - sj * sy) / den
        value = sy / n + slope * (end - 1 - sj / n)
        full = self.seen + np.arange(1, b + 1) >= w
        self.rows = ext[-(w - 1):]
        self.seen += b
        return np.where(full, value, np.nan), np.where(full, slope, np.nan)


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
        self._both = bool(cfg.drive.head and cfg.drive.tail)  # load sharing needs two drives
        self.m = m
        self.position = np.asarray(table.contact_position, dtype=float)
        self.w = max(1, int(round(m.alarm_window * sysm.layout.rate)))
        self.var = innovation_variance(sysm.H, design.gain.P_prior)
        self.y_sigma = sysm.y_sigma
        self.sensor_position = self.position[np.searchsorted(table.contact_origin,
                                                             sysm.layout.points)] \
            if table.I0 == 1 else np.full(len(sysm.layout.points), math.nan)
        self._stretches(table, sysm)
        self._carry = _Carry(self.w, 8)
        self._tension_ago = _Ring(self.w)
        rate = sysm.layout.rate
        self._resistance_ago = _Ring(max(1, int(round(m.heap_window * rate))))
        self._pretension = _Trend(int(round(m.pretension_window * rate)))
        self._rate = rate
        self.pretension = float(table.pretension)
        # one pocket of rotation (the head's pockets: the prototype has equal sprockets),
        # at most four pockets' time at the nominal speed
        pocket = 2 * math.pi / cfg.sprocket_head.pockets
        self._pocket = _PocketMean(pocket, 1.0 / rate,
                                   int(math.ceil(4 * pocket / self.nominal * rate)),
                                   6 + self._sensor_idx.size)
        self._place_ago = _Ring(self.w)
        self._running = _Running()
        self._jam_held = _Running(start=False)
        self._since_jam = _Running(start=False)
        self._since_heap = _Running(start=False)
        self._res_window_ago = _Ring(max(1, int(round(m.pretension_window * rate))))
        self._ref_n = max(1, int(round(m.pretension_window * rate)))
        self._ref_sum, self._ref_seen = 0.0, 0

    def _stretches(self, table, sysm) -> None:
        """The stretches between neighbouring tension sensors (around the loop): the
        sensors' contact points of the estimate, which sprockets each stretch holds, and
        its middle (m along the loop)."""
        idx = np.unique(np.searchsorted(table.contact_origin, sysm.layout.points, side="right")
                        - 1)
        self._sensor_idx = idx
        n, loop = table.n, float(table.loop_length)
        rows = np.asarray(sysm.model.sprocket_rows())
        q = idx.size
        holds = np.zeros((q, 2))
        mid = np.empty(q)
        for k in range(q):
            a, b = idx[k], idx[(k + 1) % q]
            span = (b - a) % n or n  # elements a + 1 .. b (around the loop)
            elems = (a + 1 + np.arange(span)) % n
            holds[k] = np.isin(rows, elems)
            pa, pb = self.position[a], self.position[b]
            length = (pb - pa) % loop or loop
            mid[k] = (pa + length / 2) % loop
        self._holds = holds
        self._stretch_mid = mid
        self._radii = np.asarray(table.radii, dtype=float)

    def _added_resistance(self, at: np.ndarray, d_torque: np.ndarray) -> np.ndarray:
        """Middle of the stretch that took up the most resistance, per sample.

        ``at`` (b, q): the estimated tension's change over the window at the sensors'
        contact points; ``d_torque`` (b, 2): the measured torques' (N m per strand)."""
        d_w = np.roll(at, -1, axis=1) - at + (d_torque / self._radii) @ self._holds.T
        return self._stretch_mid[np.argmax(d_w, axis=1)]

    def _pretension_reference(self, pre: np.ndarray, armed: np.ndarray) -> np.ndarray:
        """The running pretension (N) the band is judged against, at each sample: the
        estimate's mean over the first ``pretension_window`` of armed samples (NaN until
        it is complete). Learned, not configured: the configured value is the rest
        pretension, not the running level (see the module docstring)."""
        out = np.full(pre.size, math.nan)
        if self._ref_seen >= self._ref_n:
            out[:] = self._ref_sum / self._ref_n
            return out
        idx = np.flatnonzero(armed)[: self._ref_n - self._ref_seen]
        self._ref_sum += float(np.sum(pre[idx]))
        self._ref_seen += idx.size
        if self._ref_seen >= self._ref_n:
            out[idx[-1] + 1:] = self._ref_sum / self._ref_n
        return out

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
        with np.errstate(invalid="ignore"):
            measured_max = np.nanmax(np.where(np.isnan(data.tension), -np.inf, data.tension),
                                     axis=1)
        measured_max = np.where(np.isfinite(measured_max), measured_max, np.nan)
        # torques, speeds and the strands' resistance over whole pockets of rotation (the
        # polygon action removed); the encoders' difference of a break is judged as read
        res = np.asarray(est.resistance, dtype=float)
        with np.errstate(invalid="ignore"):
            turn = np.nanmean(speed, axis=1) if speed.size else np.empty(0)
        at_sensors = tension[:, self._sensor_idx]
        pm = self._pocket.mean(np.column_stack([torque, np.nan_to_num(speed), res,
                                                at_sensors]), turn)
        p_torque, p_speed, p_res, p_sensors = pm[:, 0:2], pm[:, 2:4], pm[:, 4:6], pm[:, 6:]
        run_s = self._running.seconds(np.asarray(est.time, dtype=float),
                                      p_speed.mean(axis=1) >= m.running_speed * self.nominal,
                                      1.0 / self._rate)
        armed = run_s >= m.settle_time
        # the jam is judged as read, to be seen within tens of ms: the two drives' polygon
        # ripples are partly in antiphase (correlation -0.76 on the prototype, paper
        # preset), so their sum ripples by 7 % of the two rated torques (1 sigma; 43 %
        # peak to peak) against a rise of 50 % asked for, together with a fall of the
        # encoders' mean (0.9 % peak to peak) by 0.5 %
        scal = np.column_stack([measured_max, torque.sum(axis=1), speed.mean(axis=1), nis,
                                speed[:, 0], speed[:, 1], torque[:, 0], torque[:, 1]])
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
        # the encoders part for a moment after a break (the drives then run at their own
        # synchronous speeds): the largest difference over the window
        diff = np.abs(ext[:, 4] - ext[:, 5])
        peak = np.array([np.nanmax(diff[max(0, j - self.w):j + 1]) for j in k]) if b else diff
        apart = peak > m.break_speed_difference
        drop = self._tension_ago.ago(tension) - tension
        # and the largest measured tension below the pretension: in a closed loop the
        # largest tension is at least the mean one (the pretension), so only an open loop
        # falls below it; a jam's tension spike relaxing to the running level halves the
        # largest tension too, but not below the pretension
        open_loop = now[:, 0] < self.pretension
        out["chain_break"] = (np.where(apart & open_loop, ratio, 1.0),
                              self.position[np.argmax(drop, axis=1)])

        rise = (now[:, 1] - then[:, 1]) / (2 * self.rated)
        fall = (then[:, 2] - now[:, 2]) / self.nominal
        jam = np.where(full & (rise > m.jam_torque_rise), fall, 0.0)
        # the jam as its alarm sees it: past its limit for on_delay
        t_est = np.asarray(est.time, dtype=float)
        held = self._jam_held.seconds(t_est, jam > m.jam_speed_fall, 1.0 / self._rate)
        since_jam = self._since_jam.seconds(t_est, held < m.on_delay, 1.0 / self._rate)
        # placed by the force balance of pocket means (the prototype's tension at a sensor
        # steps by up to 9 kN with the polygon phase, more than a heap adds)
        place_now = np.column_stack([p_sensors, p_torque])
        place_then = self._place_ago.ago(place_now)
        where = self._added_resistance(place_now[:, :-2] - place_then[:, :-2],
                                       place_now[:, -2:] - place_then[:, -2:])
        out["jam"] = (jam, where)

        # over heap_window: the strands' resistance, and for the place the tension at the
        # sensors and the torques (a heap's rise takes longer than alarm_window)
        heap_now = np.column_stack([p_res, p_sensors, p_torque])
        heap_then = self._resistance_ago.ago(heap_now)
        res_rise = np.max(heap_now[:, :2] - heap_then[:, :2], axis=1)
        heap_where = self._added_resistance(heap_now[:, 2:-2] - heap_then[:, 2:-2],
                                            heap_now[:, -2:] - heap_then[:, -2:])
        # judged once the value heap_window earlier was itself armed
        # and not within heap_window of a jam: a stuck scraper raises the resistance
        # estimate as a heap does (by its force), but abruptly, with the speed falling;
        # the jam is the alarm that says so
        # and only while the drives took the resistance up: in steady running their
        # torques' sum over R is the loop's trough resistance, so a heap raises it (the
        # paper preset: x5 over 2 m, 45 % of the rated torques), while the estimate's split
        # of the resistance between the strands also moves when the drives share the load
        # differently (unequal speeds: the sum unchanged)
        heap_torque = (heap_now[:, -2:].sum(axis=1) - heap_then[:, -2:].sum(axis=1)) \
            / (2 * self.rated)
        heap_judged = (run_s >= m.settle_time + m.heap_window) & (since_jam > m.heap_window) \
            & (heap_torque > m.heap_torque_rise)
        out["coal_heap"] = (np.where(heap_judged, res_rise, math.nan), heap_where)
        since_heap = self._since_heap.seconds(
            t_est, ~(heap_judged & (res_rise > m.heap_resistance_rise)), 1.0 / self._rate)

        pre = np.asarray(est.pretension, dtype=float)
        level, slope = self._pretension.fit(pre - self.pretension)
        ref = self._pretension_reference(pre, armed)
        projected = (self.pretension + level + slope * self._rate * m.pretension_horizon) \
            / ref
        # not within pretension_window of a jam or a heap: the observer's model (uniform
        # resistance along each strand) explains part of a local resistance step by its
        # pretension, and a trend line over a step is no slow loss of the take-up
        # and only while the estimate's resistance is steady over the window: a take-up
        # losing pressure changes the pretension, not the resistance, while the estimate
        # absorbs a standing jam by ramping both (measured: x1000 at one element, the
        # resistance 1 -> 8 and the pretension 50 -> 58 kN within 0.9 s)
        res_moved = np.max(np.abs(p_res - self._res_window_ago.ago(p_res)), axis=1)
        calm = (np.minimum(since_jam, since_heap) > m.pretension_window) \
            & (res_moved < m.heap_resistance_rise)
        projected = np.where(armed & calm, projected, math.nan)
        out["pretension_low"] = (projected, np.full(b, math.nan))
        out["pretension_high"] = (projected, np.full(b, math.nan))

        total = np.abs(p_torque).sum(axis=1)
        imb = np.where(self._both & armed & (total > 0.05 * self.rated),
                       np.abs(p_torque[:, 0] - p_torque[:, 1]) / np.maximum(total, 1e-300),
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
