"""The live service: a source, the streaming estimator, alarms, history and outputs.

.. code-block:: text

    source ──blocks──▶ bounded asyncio.Queue ──▶ estimator thread: Estimator (observe) on
                                                 each block, alarm values, AlarmBook,
                                                 history ──▶ Snapshot ──▶ outputs

One :class:`chaintension.observe.estimator.Estimator` runs over the stream in blocks
(:func:`chaintension.observe.estimator.run_rows`, the same code as a batch estimate, so a
replayed record gives the numbers of ``chaintension estimate``); its observer is designed
from the first block's sensors with the configured noise
(:func:`chaintension.observe.pipeline.design_for_data`). The estimator runs in one worker
thread so that the source keeps reading while a block is estimated. When sensors are
flagged or die, the steady Kalman design of the remaining ones (seconds of Riccati at full
order) is made in a worker process while the stream goes on with the current design
(:mod:`chaintension.observe.availability`): the lag does not jump by the design time.

With a calibration (``Monitor(..., calibration=)``, ``monitor --calibration FILE``) the
tension and its band are the calibrated estimator's over the stream
(:class:`chaintension.observe.calibration_stream.CalibratedStream`, the same correction as
``estimate --observer calibrated``, with what reads the whole record taken over the
samples so far): the alarms, the history, the snapshot and the page show it; the Kalman
observer still gives the pretension, the resistance and its fault monitor, and a sensor
either check flags is flagged.

The queue between the source and the estimator holds ``queue_blocks`` blocks; when it is
full the source waits (a replay slows down, a live source buffers in its client), so no
sample is dropped. The lag from each sample's availability (:attr:`SourceBlock.wall`) to
its estimate is measured for every sample (:class:`LatencyStats`: p50, p99, max) and
reported, with the time the source spent waiting on a full queue.

What a page, an OPC UA server or an MQTT publisher needs is :meth:`Monitor.snapshot`
(the latest estimate, :class:`Snapshot`), :attr:`Monitor.alarms` (the
:class:`chaintension.live.book.AlarmBook`: states, log, acknowledge with credentials) and
:meth:`Monitor.status`; outputs (:class:`Output`) are called with a new snapshot at
``publish_rate``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time as _time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from threadpoolctl import threadpool_limits

from ..config import ConveyorConfig
from ..errors import DataError
from ..io.sensor_table import SensorData
from ..model.chain import ChainModel, build_model
from ..observe.estimator import EstimateResult, Estimator, run_rows
from ..observe.pipeline import design_for_data, record_layout
from .auth import Users
from .book import AlarmBook
from .conditions import Conditions, alarm_specs
from .history import RollingHistory, history_every, row_bytes
from .sources import Source, SourceBlock

__all__ = ["LatencyStats", "Monitor", "MonitorReport", "Output", "Snapshot"]


class LatencyStats:
    """Lags of the most recent samples (a ring of ``size``) and their extremes, s."""

    def __init__(self, size: int = 1 << 16) -> None:
        self._ring = np.zeros(size)
        self._n = 0
        self.max = 0.0

    def add(self, lags: np.ndarray) -> None:
        lags = np.asarray(lags, dtype=float).ravel()
        if lags.size == 0:
            return
        size = self._ring.size
        if lags.size >= size:
            self._ring[:] = lags[-size:]
            self._n += lags.size
        else:
            idx = (self._n + np.arange(lags.size)) % size
            self._ring[idx] = lags
            self._n += lags.size
        self.max = max(self.max, float(lags.max()))

    @property
    def count(self) -> int:
        return self._n

    def quantile(self, q: float) -> float:
        """The ``q`` quantile of the recent lags (NaN before any)."""
        n = min(self._n, self._ring.size)
        return float(np.quantile(self._ring[:n], q)) if n else math.nan


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The latest estimate, for the outputs (one contact point per array entry).

    Attributes
    ----------
    time : float, s (stream)
    wall : float, s (``time.time()`` when it was made)
    tension, tension_std : ndarray, (n,), N
    position : ndarray, (n,), m along the loop from the head
    max_tension, max_position, max_share : float
        The maximum, where it is, and its share of the breaking force.
    min_tension, min_position : float
    pretension : float, N
    resistance : ndarray, (2,)
        Estimated resistance factors of the return and carrying strands.
    speed, torque : ndarray, (2,)
        Measured head and tail sprocket speeds (rad/s) and torques (N m per strand).
    load_percent : float
        Mean drive torque over the rated torque, % (OPC 40563-2 "load").
    running : bool
        The chain moves (OPC 40563-2 state).
    direction : int
        +1 forward (the configured direction), -1 reverse, 0 stopped.
    sensors : tuple of str
    sensor_ok : ndarray of bool, (p,)
    lag : float, s
    """

    time: float
    wall: float
    tension: np.ndarray
    tension_std: np.ndarray
    position: np.ndarray
    max_tension: float
    max_position: float
    max_share: float
    min_tension: float
    min_position: float
    pretension: float
    resistance: np.ndarray
    speed: np.ndarray
    torque: np.ndarray
    load_percent: float
    running: bool
    direction: int
    sensors: tuple
    sensor_ok: np.ndarray
    lag: float

    def as_dict(self, *, arrays: bool = True) -> dict:
        """Plain numbers and lists (JSON-ready)."""
        d = {"time": float(self.time), "wall": float(self.wall),
             "max_tension": float(self.max_tension), "max_position": float(self.max_position),
             "max_share": float(self.max_share), "min_tension": float(self.min_tension),
             "min_position": float(self.min_position), "pretension": float(self.pretension),
             "resistance": [float(x) for x in self.resistance],
             "speed": [float(x) for x in self.speed],
             "torque": [float(x) for x in self.torque],
             "load_percent": float(self.load_percent), "running": bool(self.running),
             "direction": int(self.direction),
             "sensors": {n: bool(ok) for n, ok in zip(self.sensors, self.sensor_ok)},
             "lag": float(self.lag)}
        if arrays:
            d["tension"] = [round(float(x), 1) for x in self.tension]
            d["tension_std"] = [round(float(x), 1) for x in self.tension_std]
        return d


class Output(Protocol):
    """A place the service publishes to (OPC UA server, MQTT topics)."""

    name: str

    async def start(self, monitor: Monitor) -> None: ...

    async def publish(self, snap: Snapshot) -> None: ...

    async def stop(self) -> None: ...


@dataclass
class MonitorReport:
    """What a run did (:meth:`Monitor.status` while it runs)."""

    samples: int = 0
    blocks: int = 0
    stream_start: float = math.nan
    stream_end: float = math.nan
    lag_p50: float = math.nan
    lag_p99: float = math.nan
    lag_max: float = 0.0
    queue_max: int = 0
    source_wait: float = 0.0
    history: list = field(default_factory=list)
    observer: str = ""
    malformed: int = 0
    reconnects: int = 0
    gaps: list = field(default_factory=list)

    def line(self) -> str:
        span = self.stream_end - self.stream_start if self.samples else 0.0
        return (f"{self.samples} samples ({span:.3g} s of stream) in {self.blocks} blocks; "
                f"lag p50 {1e3 * self.lag_p50:.3g} ms, p99 {1e3 * self.lag_p99:.3g} ms, "
                f"max {1e3 * self.lag_max:.3g} ms; queue peak {self.queue_max} blocks, "
                f"source held back {self.source_wait:.3g} s; malformed {self.malformed}, "
                f"reconnects {self.reconnects}, gaps {len(self.gaps)}")


class Monitor:
    """Estimate, judge and publish a live stream.

    Parameters
    ----------
    cfg : ConveyorConfig
        The conveyor and its ``[monitor]`` settings.
    source : Source
    history : str or Path, optional
        Directory of the rolling history files.
    outputs : sequence of Output
    users : Users, optional
        Who may acknowledge (default: nobody).
    model : ChainModel, optional
        The observer's model (default ``build_model(cfg)``).
    duration : float, optional
        Stop after this many seconds of stream.
    say : callable, optional
        Called with a line of text for warnings and status.
    background_designs : bool
        Design the filter of a new sensor set in a worker process (default); ``False``:
        in the estimator's loop, which then stalls for the design time (the baseline of
        ``benchmarks/live_redesign_stall.py``).
    calibration : Calibration, optional
        The tension and its band from the calibrated estimator over the stream (see the
        module docstring); checked against the conveyor, the model and the stream's
        sensors before the stream starts (a :class:`DataError` says what differs).
    """

    def __init__(self, cfg: ConveyorConfig, source: Source, *, history=None, outputs=(),
                 users: Users | None = None, model: ChainModel | None = None,
                 duration: float | None = None, say=None,
                 background_designs: bool = True, calibration=None) -> None:
        self.cfg = cfg
        self.source = source
        self.model = model if model is not None else build_model(cfg)
        m = cfg.monitor
        self.history = None if history is None else RollingHistory(
            history, roll=m.history_roll, max_bytes=m.history_max_mb * 1e6,
            retention=m.history_retention, flush=m.history_flush,
            every=history_every(cfg))
        self.outputs = list(outputs)
        self.alarms = AlarmBook(alarm_specs(cfg), users or Users({}))
        self.duration = duration
        self.background_designs = bool(background_designs)
        self._say = say or (lambda line: None)
        self.latency = LatencyStats()
        self.report = MonitorReport()
        self.queue: asyncio.Queue = asyncio.Queue(maxsize=m.queue_blocks)
        self._snap: Snapshot | None = None
        self._stop = asyncio.Event()
        self._estimator: Estimator | None = None
        self.calibration = calibration
        self._calibrated = None
        self._conditions: Conditions | None = None
        self._lag_warned = 0.0
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="estimator")
        self.design = None
        self._error: BaseException | None = None
        self._last_pub = -math.inf

    # ----------------------------------------------------------------- the page's API
    def snapshot(self) -> Snapshot | None:
        """The latest estimate (``None`` before the first block)."""
        return self._snap

    def status(self) -> MonitorReport:
        """The running counts: samples, lag quantiles, queue, source's errors and gaps."""
        r = self.report
        r.lag_p50, r.lag_p99 = self.latency.quantile(0.5), self.latency.quantile(0.99)
        r.lag_max = self.latency.max
        st = self.source.stats
        r.malformed, r.reconnects, r.gaps = st.malformed, st.reconnects, list(st.gaps)
        return r

    def stop(self) -> None:
        """Ask the service to stop (from a signal handler): it finishes the queued blocks,
        closes the history files and the outputs."""
        self._stop.set()

    # ----------------------------------------------------------------- running
    async def run(self) -> MonitorReport:
        """Run until the source ends, ``duration`` is reached or :meth:`stop`."""
        loop = asyncio.get_running_loop()
        # the observer is designed before the stream starts (a replay's clock with it)
        await loop.run_in_executor(self._pool, self._start)
        started = []
        try:
            for out in self.outputs:
                await out.start(self)
                started.append(out)
        except BaseException:
            # an output that cannot start (a refused login): undo the others, then say it
            for out in reversed(started):
                await out.stop()
            await self.source.close()
            await loop.run_in_executor(self._pool, self._close_history)
            self._pool.shutdown(wait=True)
            raise
        # the stream's BLAS work is small products repeated at the sensor rate (the
        # prediction's Phi @ x of every sample, the block's tensions): OpenBLAS splits
        # them over threads that spin on each other, and on a machine whose cores other
        # jobs share that made the estimate 3.5x slower (face-300, 2 cores, loaded: 24
        # against 6.8 ms a 20 ms block). One thread while the stream runs; the designs of
        # new sensor sets run in a worker process and keep theirs. Process-wide (OpenBLAS
        # has one setting), given back when the run ends.
        blas = threadpool_limits(limits=1, user_api="blas")
        producer = asyncio.create_task(self._produce())
        stopper = asyncio.create_task(self._stop.wait())
        try:
            while True:
                get = asyncio.create_task(self.queue.get())
                done, _ = await asyncio.wait({get, stopper}, return_when="FIRST_COMPLETED")
                if get not in done:
                    get.cancel()
                    break
                blk = get.result()
                if blk is None:
                    break
                self.report.queue_max = max(self.report.queue_max, self.queue.qsize() + 1)
                snap = await loop.run_in_executor(self._pool, self._process, blk)
                if snap is not None:
                    await self._publish(snap)
                if self.duration is not None and \
                        self.report.stream_end - self.report.stream_start >= self.duration:
                    break
        finally:
            blas.restore_original_limits()
            stopper.cancel()
            producer.cancel()
            await asyncio.gather(producer, return_exceptions=True)
            await self.source.close()
            await loop.run_in_executor(self._pool, self._close_history)
            self._pool.shutdown(wait=True)
            for out in self.outputs:
                await out.stop()
        if self._error is not None:
            raise self._error
        return self.status()

    async def _produce(self) -> None:
        try:
            async for blk in self.source.blocks():
                t0 = _time.perf_counter()
                await self.queue.put(blk)
                self.report.source_wait += _time.perf_counter() - t0
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001 - handed to the consumer, raised by run()
            self._error = exc
        await self.queue.put(None)

    def _start(self) -> None:
        src = self.source
        rate = float(src.rate)
        # a two-row probe with the source's sensors and rate: the observer the pipeline
        # designs for a record like the stream (no samples are needed for the design)
        q = len(src.points)
        nan = np.full((2, q), np.nan)
        probe = SensorData(time=np.array([0.0, 1.0 / rate]), points=np.asarray(src.points),
                           tension=nan, speed=np.full((2, 2), np.nan),
                           torque=np.zeros((2, 2)))
        design, _ = design_for_data(self.model, probe, sensors=self.cfg.sensors,
                                    method=self.cfg.monitor.observer)
        self.design = design
        if self.calibration is not None:
            from ..observe.calibration_stream import CalibratedStream

            self._calibrated = CalibratedStream(self.calibration, self.model,
                                                record_layout(self.model, probe))
            st = self.calibration.settings
            self._say(f"calibrated: a correction fitted on virtual {st.plant} runs "
                      f"({', '.join(self.calibration.runs)}), base {st.base}, band {st.band}")
            if self.history is not None:  # the files say whose tension they hold
                self.history.attrs = {
                    "tension_estimator": "calibrated", "calibration_plant": st.plant,
                    "calibration_base": st.base, "calibration_band": st.band,
                    "calibration_runs": ", ".join(self.calibration.runs)}
        # new sensor sets (a sensor flagged or dead) are designed off the stream's path
        self._estimator = Estimator(design, background_designs=self.background_designs)
        self._conditions = Conditions(self.cfg, design)
        self.report.observer = design.name
        self._say(f"observer {design.name} ({design.system.kind}, "
                  f"{design.system.n_states} states) on sensors "
                  f"{', '.join(design.system.names)} at {rate:g} Hz")
        if self.history is not None:
            k = self.history.every
            row = row_bytes(design.system.tension_rows.shape[0], design.system.n_outputs)
            self._say(f"history into {self.history.directory}/: {rate / k:g} rows a second"
                      + (f" (each the mean of {k} samples)" if k > 1 else " (every sample)")
                      + f", up to {row * rate / k * 3600 / 1e9:.3g} GB an hour before "
                      "compression")

    def _process(self, blk: SourceBlock) -> Snapshot | None:
        """One block through the estimator, the alarms and the history (worker thread)."""
        data = blk.data
        n = data.time.size
        if n == 0:
            return self._snap
        if tuple(int(p) for p in data.points) != tuple(self.design.system.layout.points):
            raise DataError(f"{self.source.name}: a block measures contact points "
                            f"{[int(p) for p in data.points]}, the stream began with "
                            f"{list(self.design.system.layout.points)}")
        if self.report.blocks == 0:
            self.report.stream_start = float(data.time[0])
        res = run_rows(self._estimator, data, 0, n)
        if self._calibrated is not None:
            res = self._corrected(res, self._calibrated.step(data))
        values = self._conditions.evaluate(res, data)
        self.alarms.update(res.time, values)
        if self.history is not None:
            self.history.append(res)
        done = _time.time()
        lags = done - blk.wall
        self.latency.add(lags)
        r = self.report
        r.samples += n
        r.blocks += 1
        r.stream_end = float(data.time[-1])
        lag = float(lags[0])
        if lag > self.cfg.monitor.lag_warning and done - self._lag_warned > 10.0:
            self._lag_warned = done
            self._say(f"warning: falling behind: lag {lag:.3g} s at stream time "
                      f"{r.stream_end:.3f} s, {self.queue.qsize()} blocks queued")
        self._snap = self._make_snapshot(res, data, done, lag)
        return self._snap

    @staticmethod
    def _corrected(res: EstimateResult, cal) -> EstimateResult:
        """The Kalman block ``res`` with the calibrated block's tension and band, and the
        sensors either check flagged (the earlier flag's time)."""
        fault = res.sensor_fault | cal.sensor_fault
        when = np.where(res.sensor_fault & cal.sensor_fault,
                        np.minimum(res.fault_time, cal.fault_time),
                        np.where(res.sensor_fault, res.fault_time, cal.fault_time))
        return dataclasses.replace(res, tension=cal.tension, tension_std=cal.tension_std,
                                   sensor_fault=fault, fault_time=np.where(fault, when, -1.0))

    def _make_snapshot(self, res: EstimateResult, data, wall: float, lag: float) -> Snapshot:
        t = res.tension[-1]
        pos = self._conditions.position
        i, j = int(np.argmax(t)), int(np.argmin(t))
        speed = data.speed[-1]
        speed = np.where(np.isnan(speed), res.speed[-1], speed)
        torque = np.nan_to_num(data.torque[-1])
        rated = self.cfg.drive.rated_torque / self.cfg.chain.strands
        mean_speed = float(np.mean(speed))
        moving = abs(mean_speed) > 0.01 * self.cfg.drive.speed
        return Snapshot(
            time=float(res.time[-1]), wall=wall, tension=t, tension_std=res.tension_std[-1],
            position=pos, max_tension=float(t[i]), max_position=float(pos[i]),
            max_share=float(t[i] / self.cfg.chain.breaking_force),
            min_tension=float(t[j]), min_position=float(pos[j]),
            pretension=float(res.pretension[-1]), resistance=res.resistance[-1].copy(),
            speed=np.asarray(speed, dtype=float), torque=torque,
            load_percent=float(100 * np.mean(np.abs(torque)) / rated), running=bool(moving),
            direction=int(np.sign(mean_speed)) if moving else 0,
            sensors=tuple(self.design.system.names), sensor_ok=~res.sensor_fault.copy(),
            lag=lag)

    async def _publish(self, snap: Snapshot) -> None:
        period = 1.0 / self.cfg.monitor.publish_rate
        now = _time.monotonic()
        if now - self._last_pub < period:
            return
        self._last_pub = now
        for out in self.outputs:
            await out.publish(snap)

    def _close_history(self) -> None:
        regimes = getattr(self._estimator, "regimes", None)
        if regimes is not None:
            regimes.close()
        if self.history is not None:
            path = self.history.close()
            self.report.history = list(self.history.closed)
            if path is not None:
                self._say(f"history closed: {path}")
