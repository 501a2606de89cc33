"""The RK4 method's stability region, which the explicit steppers size their step by.

Its own module, under the plants and the integrators, because both need it: a plant bounds
its spectrum, the integrator picks the step
(:func:`chaintension.simulation.integrate.rk4_stable_step`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rk4_stability_radius"]


def rk4_stability_radius(angle: np.ndarray) -> np.ndarray:
    """Distance from 0 to the RK4 stability boundary along rays ``exp(i angle)``.

    The stability function is ``R(z) = 1 + z + z**2/2 + z**3/6 + z**4/24``; the radius is
    the first ``r`` where ``|R(r exp(i angle))| > 1`` on a fine scan (the region is not
    star-shaped near the imaginary axis, so no bisection). 2.785 on the negative real axis,
    2.828 on the imaginary axis.
    """
    r = np.linspace(0.0, 4.0, 8001)[1:]
    z = r[None, :] * np.exp(1j * np.asarray(angle, dtype=float))[:, None]
    rz = np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
    out = (rz > 1 + 1e-12)
    first = np.where(out.any(axis=1), out.argmax(axis=1), r.size - 1)
    return r[np.maximum(first - 1, 0)]
