"""Steady-state Kalman filtering with sensors that drop out: one design per available set.

The exact filter for missing samples propagates its covariance every step (``kalman-tv``,
``O(N**3)`` per sample, slower than real time at full order). Real sensor records have two
kinds of gaps, and each has a cheap treatment that stays close to it:

- **short gaps** (a sample or a few lost): the covariance has no time to move far from the
  steady one, so the update uses the gain of the available subset computed from the
  steady prior ``P``, ``K_S = P H_S^T (H_S P H_S^T + I)^{-1}``, and reports that update's
  exact posterior 1-sigma,
  ``var_i = (R P R^T)_ii - (G_S S^{-1} G_S^T)_ii`` with ``G = R P H^T`` and
  ``S = H_S P H_S^T + I`` (``R`` the tension rows): ``O(n p**2)`` once per pattern of
  missing channels, cached;
- **long outages** (a dead sensor, a flagged fault): a channel missing for longer than
  ``redesign_after_s`` leaves the steady design, and the filter switches to the steady
  Kalman design of the remaining sensors (the Riccati equation again, once per set of
  remaining sensors, cached; the design time of the observer). It switches back when the
  channel returns.

A new set's Riccati equation takes seconds at full order (5 s for the ``paper`` preset on
one core); a live stream cannot wait for it. With ``background=True`` the design is made
in a worker process and, until it is ready, the filter goes on with the regime it was
using, updated with the available subset of its outputs (the short-gap treatment above:
exact for the update, from that regime's steady prior): the stream never stalls, and the
new design takes over from the first sample after it is done. One design is made at a
time, and only for the newest set: when sensors are lost one after another while a design
is being made, the sets in between are never designed (under load a design takes tens of
seconds, and a queue of superseded sets would hold the newest one back by all of them);
when the design in progress is done, the newest set still wanted is started. The design
in progress is not cancelled when a newer set supersedes it: a pool process cannot be
interrupted, only killed and spawned again (a second or two of start and imports, during
which nothing is designed), its result is kept for when that set comes back (a sensor
that drops out and recovers), and a cancel on every change would let two sensors that
flicker by turns starve every design. A process,
not a thread: SciPy's QZ solver holds the interpreter lock for most of its seconds (in a
thread the design stalls the stream nearly as long as it takes:
``benchmarks/live_redesign_stall.py`` compares the three). Without it
(batch estimation) the design is made at once, so that a record's result does not depend
on timing.

What this leaves out is the covariance's transient at each switch (the exact filter's
uncertainty grows over the filter's settling time after a sensor dies, and shrinks when it
returns); the tests measure the difference against ``kalman-tv``.
"""

from __future__ import annotations

import multiprocessing
from collections import OrderedDict
from dataclasses import dataclass, field
from multiprocessing.pool import ThreadPool

import numpy as np

from .gains import Gain, ObserverError, design_kalman
from .system import ObserverSystem

__all__ = ["Regime", "SteadyRegimes", "BoundedCache", "REDESIGN_AFTER_S", "PATTERNS_KEPT"]

#: A channel missing for at least this long (s) makes the filter use the design without it.
REDESIGN_AFTER_S = 0.1

#: Patterns of missing channels whose gains and 1-sigma are kept per design (random
#: dropouts over q sensors make up to 2**(q + 2) patterns: a long record must not keep
#: them all; the least recently used are recomputed when they come back).
PATTERNS_KEPT = 512


class BoundedCache(OrderedDict):
    """A dict that keeps its ``maxsize`` most recently used entries."""

    def __init__(self, maxsize: int = PATTERNS_KEPT) -> None:
        super().__init__()
        self.maxsize = maxsize

    def __getitem__(self, key):
        value = super().__getitem__(key)
        self.move_to_end(key)
        return value

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        self.move_to_end(key)
        while len(self) > self.maxsize:
            self.popitem(last=False)


@dataclass(eq=False)
class Regime:
    """The steady design for one set of available outputs.

    Attributes
    ----------
    keep : ndarray of bool, (p,)
    gain : Gain
    cache : BoundedCache
        Memo for :func:`chaintension.observe.filter.update` (subset gains by mask).
    """

    keep: np.ndarray
    gain: Gain
    cache: dict = field(default_factory=BoundedCache)
    _prior_var: np.ndarray | None = None
    _g: np.ndarray | None = None
    _post_std: np.ndarray | None = None
    _std: dict = field(default_factory=BoundedCache)


def design_job(system: ObserverSystem, keep: np.ndarray) -> Gain | None:
    """The steady Kalman gain for the outputs ``keep``, or ``None`` where they cannot make
    the model detectable (module level: it runs in the worker process too)."""
    try:
        return design_kalman(system, outputs=keep)
    except ObserverError:
        return None


class SteadyRegimes:
    """Steady designs of one observer by set of available outputs, made on first use.

    Parameters
    ----------
    system : ObserverSystem
    gain : Gain
        The design with every output (the regime of a complete record).
    tension_std : callable
        ``P -> (n_obs,)`` 1-sigma of the tension at every contact point from a covariance.
    """

    def __init__(self, system: ObserverSystem, gain: Gain, tension_std, *,
                 background: bool = False) -> None:
        self.system = system
        self._tension_std = tension_std
        self.full = Regime(keep=np.ones(system.n_outputs, bool), gain=gain)
        self._regimes: dict[bytes, Regime | None] = {self.full.keep.tobytes(): self.full}
        self.redesigns = 0
        self.design_s = 0.0
        #: Make new designs in a worker process (see the module docstring).
        self.background = bool(background)
        #: Samples updated with a stand-in regime while a design was being made.
        self.stand_in_steps = 0
        #: Sets asked for while another was being designed and replaced by a newer one
        #: before their design could start (never designed, unless they come back).
        self.superseded = 0
        self._job = None     # (key, keep, AsyncResult): the one design being made
        self._wanted = None  # (key, keep): the newest set asked for meanwhile
        self._pool = None
        self._current = self.full

    #: ``(system, keep) -> Gain or None``; a module-level function (it is sent to the
    #: worker process by name).
    designer = staticmethod(design_job)
    #: ``"process"``; ``"thread"`` only to measure why not (the benchmark's comparison).
    worker = "process"

    def _store(self, key: bytes, keep: np.ndarray, gain: Gain | None) -> None:
        if gain is None:
            self._regimes[key] = None
            return
        self._regimes[key] = Regime(keep=np.array(keep, bool), gain=gain)
        self.redesigns += 1
        self.design_s += gain.design_s

    def regime(self, keep: np.ndarray) -> Regime:
        """The steady design for the outputs ``keep``; the complete design when the
        remaining sensors cannot make the model detectable (then the frozen-covariance
        subset update of the complete design is what is left). In the background mode a
        set not designed yet gets the regime in use until its design is ready; while another
        set is being designed, only the newest set asked for is designed next."""
        keep = np.asarray(keep, bool)
        key = keep.tobytes()
        if key not in self._regimes:
            if not self.background:
                self._store(key, keep, self.designer(self.system, keep))
            else:
                self._harvest()
                if key not in self._regimes:
                    if self._job is None:
                        self._submit(key, keep)
                    elif self._job[0] != key and (self._wanted is None
                                                  or self._wanted[0] != key):
                        # a newer set while another is designed: the newest waits, the
                        # one it replaces (if any) is dropped
                        if self._wanted is not None and self._wanted[0] not in self._regimes:
                            self.superseded += 1
                        self._wanted = (key, keep.copy())
                    self.stand_in_steps += 1
                    return self._current
        self._current = self._regimes[key] or self.full
        return self._current

    def _submit(self, key: bytes, keep: np.ndarray) -> None:
        if self._pool is None:
            # on first need (most streams never lose a sensor); spawn, not fork: the
            # caller runs threads. Its start (a second or two) is covered by the stand-in
            # like the design
            self._pool = (ThreadPool(1) if self.worker == "thread"
                          else multiprocessing.get_context("spawn").Pool(1))
        if self._wanted is not None and self._wanted[0] == key:
            self._wanted = None
        self._job = (key, keep.copy(), self._pool.apply_async(self.designer,
                                                              (self.system, keep.copy())))

    def _harvest(self) -> None:
        """Keep the design in progress if it is done (a cheap check: every sample)."""
        if self._job is not None and self._job[2].ready():
            key, keep, job = self._job
            self._job = None
            self._store(key, keep, job.get())

    def wait(self, timeout: float | None = None) -> None:
        """Wait for the design being made, then for the newest set asked for meanwhile
        (tests; ``timeout`` for each)."""
        for _ in range(2):
            if self._job is None and self._wanted is not None:
                key, keep = self._wanted
                self._wanted = None
                if key not in self._regimes:
                    self._submit(key, keep)
            if self._job is None:
                return
            self._job[2].wait(timeout)
            self._harvest()

    def close(self) -> None:
        """Stop the worker process (a design still being made is dropped)."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        self._job = self._wanted = None

    def std(self, regime: Regime, mask: np.ndarray) -> np.ndarray:
        """Posterior 1-sigma of the tension after an update with the outputs ``mask``
        (a subset of ``regime.keep``) from the regime's steady prior, (n_obs,), scaled
        like the tension rows."""
        if regime._post_std is None:
            regime._post_std = self._tension_std(regime.gain.P_post)
        if np.array_equal(mask, regime.keep):
            return regime._post_std
        key = mask.tobytes()
        if key in regime._std:
            return regime._std[key]
        sysm = self.system
        p_prior = regime.gain.P_prior
        if regime._g is None:
            regime._prior_var = self._tension_std(p_prior) ** 2
            regime._g = np.asarray(sysm.tension_rows @ (p_prior @ sysm.H.T))
        var = regime._prior_var
        if mask.any():
            h = sysm.H[mask]
            s = h @ p_prior @ h.T + np.eye(h.shape[0])
            g = regime._g[:, mask]
            var = var - np.einsum("ij,ij->i", np.linalg.solve(s, g.T).T, g)
        std = np.sqrt(np.maximum(var, 0.0))
        regime._std[key] = std
        return std
