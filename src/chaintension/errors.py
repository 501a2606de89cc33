"""The package's own exceptions.

Every error a user can cause derives from :class:`ChaintensionError`, so the command line
can turn it into one line on stderr and exit code 2 without a traceback.
"""

from __future__ import annotations

__all__ = ["ChaintensionError", "ConfigError", "ModelError", "SimulationError", "DataError",
           "OutputError", "DataWarning", "plain"]


class ChaintensionError(Exception):
    """Base class of all errors caused by the user's input."""


class ConfigError(ChaintensionError, ValueError):
    """A conveyor configuration is malformed, unknown or out of range."""


class ModelError(ChaintensionError, ValueError):
    """A model cannot be built or transformed as asked (for example lumping)."""


class SimulationError(ChaintensionError, ValueError):
    """A simulation was asked for with settings that cannot work (step, solver, plant)."""


class DataError(ChaintensionError, ValueError):
    """Sensor or result data are malformed."""


class OutputError(ChaintensionError, OSError):
    """An output file cannot be written where asked (a folder, read-only, full disk, an
    input of the same command, a path another run is writing)."""


class DataWarning(UserWarning):
    """Data were read or used with a correction the user should know of (a cut-off last
    line dropped, impossible readings treated as missing, a sample rate other than the
    configured one). The command line prints each as one ``warning:`` line."""


def plain(value) -> str:
    """``repr`` of a value for a message, NumPy scalars and arrays as plain Python numbers
    and lists (``3`` and ``[1.5, 2.0]``, never ``np.int64(3)`` or ``array([1.5, 2.])``)."""

    def py(v):
        if hasattr(v, "tolist") and not isinstance(v, (str, bytes)):
            return v.tolist()
        if isinstance(v, (list, tuple)):
            return type(v)(py(x) for x in v)
        return v

    return repr(py(value))
