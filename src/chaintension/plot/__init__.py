"""Figures (a leaf: the library imports without matplotlib; only this package needs it).

Every ``plot_*`` function takes a result :class:`xarray.Dataset` (the layout of
:mod:`chaintension.simulation.run`), draws on ``ax`` (created when ``None``) and returns it.

One module per figure family: :mod:`.series` a run's tension over time and loop position,
at a few points, and its drives; :mod:`.estimates` an estimate against the truth (the RMS
error along the loop, the estimate figure) and the fitted process noise; :mod:`.snapshot`
the chain at one instant (the loop, the face view); :mod:`.placement` sensor placement.
matplotlib is imported inside the functions that draw.
"""

from .estimates import estimate_figure, plot_rms_along_loop, steady_window, tuning_figure
from .placement import placement_curve_figure, placement_layout_figure
from .series import (
    default_points,
    plot_drives,
    plot_tension_map,
    plot_tension_surface,
    plot_tension_trajectories,
    simulation_figure,
)
from .snapshot import face_figure, plot_loop

__all__ = ["default_points", "plot_tension_map", "plot_tension_surface",
           "plot_tension_trajectories",
           "plot_drives", "plot_rms_along_loop", "simulation_figure", "estimate_figure",
           "face_figure", "plot_loop", "placement_curve_figure", "placement_layout_figure",
           "steady_window", "tuning_figure"]
