"""The live page: the tension along the face in a browser (ASGI, WebSocket, uPlot).

Layer 8, over the monitoring service (:mod:`chaintension.live`), which it serves to a
browser (:class:`~.output.WebOutput`, ``chaintension monitor --http``).
:func:`~.frames.face_layout` and :func:`~.frames.face_frame` make what the page is sent
(decimated on the server), :class:`~.hub.Hub` fans frames out to clients with memory
bounded per client, :func:`~.app.create_app` is the Starlette app (face view, trends,
alarms with authenticated acknowledge and shelve, history playback), :mod:`.auth` the
logins, :mod:`.history` the history files, :func:`~.serve.serve` runs it with uvicorn.
"""

from .app import STATIC, AlarmBoard, create_app
from .auth import Sessions
from .frames import FaceLayout, Sample, face_frame, face_layout
from .history import HistoryFile, history_files, window_samples
from .hub import Client, Hub
from .server import DEFAULT_BIND, parse_bind, publish_history, serve

__all__ = ["DEFAULT_BIND", "STATIC", "AlarmBoard", "Client", "FaceLayout", "HistoryFile", "Hub",
           "Sample", "Sessions", "create_app", "face_frame", "face_layout", "history_files",
           "parse_bind", "publish_history", "serve", "window_samples"]
