"""The live service: sources, the streaming estimator in blocks, alarms, history, outputs.

Layer 7, between :mod:`chaintension.study` and the command line: small adapters over
:mod:`chaintension.io` (sensor data) and :mod:`chaintension.observe` (one
:class:`~chaintension.observe.Estimator`). :mod:`.sources` the source protocol and
``replay:``; :mod:`.service` the :class:`Monitor` (bounded queue, lag, snapshots);
:mod:`.history` rolling netCDF files; :mod:`.alarms` the ISA-18.2 state machine (pure);
:mod:`.conditions` the alarm set; :mod:`.book` the service's alarms and the operators'
actions; :mod:`.auth` who may acknowledge.
"""

from .alarms import (
           STATES,
           AlarmError,
           AlarmSpec,
           AlarmState,
           acknowledge,
           initial_state,
           shelve,
           step,
           unshelve,
)
from .auth import Users, hash_password, load_users
from .book import AlarmBook, AlarmEvent
from .conditions import ALARMS, Conditions, alarm_specs
from .history import RollingHistory, history_files, recover
from .service import LatencyStats, Monitor, MonitorReport, Output, Snapshot
from .sources import (
           SOURCES,
           ReplaySource,
           Source,
           SourceBlock,
           SourceStats,
           open_source,
           register_source,
)

__all__ = ["ALARMS", "AlarmBook", "AlarmError", "AlarmEvent", "AlarmSpec", "AlarmState",
           "Conditions", "LatencyStats", "Monitor", "MonitorReport", "Output", "ReplaySource",
           "RollingHistory", "SOURCES", "STATES", "Snapshot", "Source", "SourceBlock",
           "SourceStats", "Users", "acknowledge", "alarm_specs", "hash_password",
           "history_files", "initial_state", "load_users", "open_source", "recover",
           "register_source", "shelve", "step", "unshelve"]
