"""MQTT: source ``mqtt://HOST:PORT/TOPIC`` and the published topics (aiomqtt, paho-mqtt 2).

**Source.** Each message on ``TOPIC`` is JSON with the sensor table's columns
(:mod:`chaintension.io.sensor_table`): one sample (``{"time": 0.001, "tension_0": 50172.8, ...,
"torque_tail": 94.85}``) or a compact batch of samples, every column a list of the same
length (``{"time": [...], "tension_0": [...], ...}``); ``null`` is a missing sample. The
tension columns are those of the configured sensors; sample times are the message's
``time``, the availability its arrival. A message that cannot be read (not JSON, a
column missing or of another length, a time not after the last) is counted in
``stats.malformed`` and logged, never fatal. A lost broker is retried with a doubling
back-off (0.25 s to 8 s), the topic subscribed again, and the stream time between the last
sample before and the first after is recorded as a gap.

**Output.** ``--publish mqtt://HOST:PORT/PREFIX`` publishes, at ``[monitor] publish_rate``,
``PREFIX/estimate`` (the snapshot: tension and 1 sigma at every contact point, maxima and
minima with positions, pretension, resistances, sensor health, lag) and ``PREFIX/alarms``
(every alarm's state), as JSON; it reconnects the same way and skips snapshots while the
broker is away (the history keeps them all).

**Security** (:class:`MqttSecurity`, from ``[monitor]``). A user name and a password file
(``mqtt_user``, ``mqtt_password_file``), and TLS (``mqtt_tls``, or the scheme
``mqtts://``, port 8883 by default) verified against ``mqtt_ca_file`` (or the system's
CAs) with the broker's host name checked, optionally with a client certificate. A broker
that refuses the login or whose certificate does not verify is one error line at once
(no retry: it cannot help); so is one that refuses the client's certificate or wants one
(``require_certificate``: mosquitto ends the TLS session with an alert, which paho logs
and aiomqtt does not report, waiting for its connect timeout instead; :func:`_client`
turns that alert into the error). The password is never logged nor put into a message.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import ssl
import time as _time
from dataclasses import dataclass
from urllib.parse import urlsplit

import aiomqtt
import numpy as np

from ..errors import DataError
from ..io.layout import layout_from_config
from ..io.sensor_table import SensorData
from .sources import SourceBlock, SourceStats

__all__ = ["MqttOutput", "MqttSecurity", "MqttSource", "open_mqtt", "parse_mqtt_url",
           "decode_samples"]

_log = logging.getLogger("chaintension.live.mqtt")
_MIN_BACKOFF, _MAX_BACKOFF = 0.25, 8.0


def parse_mqtt_url(url: str) -> tuple[str, int, str]:
    """``mqtt://HOST:PORT/TOPIC`` (or ``mqtts://``, TLS) -> ``(host, port, topic)``.

    Raises
    ------
    DataError
        Another scheme, no host or topic, or a bad port.
    """
    parts = urlsplit(url)
    try:
        port = parts.port or (8883 if parts.scheme == "mqtts" else 1883)
    except ValueError:
        port = -1
    topic = parts.path.lstrip("/")
    if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname or not topic \
            or not 0 < port < 65536:
        raise DataError(f"MQTT {url!r}: expected mqtt://HOST:PORT/TOPIC or "
                        "mqtts://HOST:PORT/TOPIC")
    return parts.hostname, port, topic


@dataclass(frozen=True)
class MqttSecurity:
    """MQTT login and TLS settings (file names, never a password; see the module docstring).

    Attributes
    ----------
    user, password_file : str
    tls : bool
    ca_file, certificate, private_key : str
        PEM files: the CA of the broker's certificate (empty: the system's), and a client
        certificate and its key (empty: none).
    """

    user: str = ""
    password_file: str = ""
    tls: bool = False
    ca_file: str = ""
    certificate: str = ""
    private_key: str = ""

    @classmethod
    def from_config(cls, cfg) -> MqttSecurity:
        m = cfg.monitor
        return cls(user=m.mqtt_user, password_file=m.mqtt_password_file, tls=m.mqtt_tls,
                   ca_file=m.mqtt_ca_file, certificate=m.mqtt_certificate,
                   private_key=m.mqtt_private_key)

    def client_args(self, *, tls: bool = False) -> dict:
        """Keyword arguments of :class:`aiomqtt.Client` (``tls``: the URL asks for it).

        Raises
        ------
        DataError
            A password, CA, certificate or key file that cannot be read (the message
            names the file, never a password).
        """
        out: dict = {}
        if self.user:
            out["username"] = self.user
            out["password"] = _read_secret(self.password_file)
        if self.tls or tls:
            try:
                ctx = ssl.create_default_context(cafile=self.ca_file or None)
            except (OSError, ssl.SSLError) as exc:
                raise DataError(f"monitor.mqtt_ca_file {self.ca_file!r}: cannot read a CA "
                                f"certificate from it ({_why(exc)})") from None
            if self.certificate:
                try:
                    ctx.load_cert_chain(self.certificate, self.private_key)
                except (OSError, ssl.SSLError) as exc:
                    raise DataError(f"monitor.mqtt_certificate {self.certificate!r} with "
                                    f"monitor.mqtt_private_key {self.private_key!r}: cannot "
                                    f"load them ({_why(exc)})") from None
            out["tls_context"] = ctx
        return out


def _why(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or getattr(exc, "reason", None) or type(exc).__name__


def _read_secret(path: str) -> str:
    try:
        lines = open(path, encoding="utf-8").read().splitlines()  # noqa: SIM115
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"monitor.mqtt_password_file {path!r}: cannot read it "
                        f"({_why(exc)})") from None
    if not lines or not lines[0]:
        raise DataError(f"monitor.mqtt_password_file {path!r}: expected the password on its "
                        "first line")
    return lines[0]


#: CONNACK reason codes (MQTT 3.1.1 and 5) by which a broker refuses the login.
_REFUSED = {4: "bad user name or password", 5: "not authorised (wrong user name or "
            "password, or no login)", 134: "bad user name or password",
            135: "not authorised (wrong user name or password, or no login)", 138: "banned"}


def refusal(exc: BaseException) -> str | None:
    """What a refused connection means (a line), or ``None`` for another failure
    (the broker away: retry)."""
    rc = getattr(exc, "rc", None)
    code = getattr(rc, "value", rc)
    if isinstance(code, int) and code in _REFUSED:
        return f"{_REFUSED[code]} (code {code})"
    cause = exc.__cause__ or exc.__context__
    text = str(exc)
    if isinstance(cause, ssl.SSLCertVerificationError) or "CERTIFICATE_VERIFY_FAILED" in text:
        reason = getattr(cause, "verify_message", None) or "certificate verify failed"
        return f"TLS: the broker's certificate does not verify ({reason})"
    if "Bad user name or password" in text or "Not authorized" in text:
        return text.strip()
    for alert, meaning in _TLS_ALERTS.items():
        if f"ALERT_{alert}" in text:
            return f"TLS: {meaning} (alert {alert.lower().replace('_', ' ')})"
    return None


#: TLS alerts of a broker that refuses the client's certificate (or its absence).
_TLS_ALERTS = {
    "CERTIFICATE_REQUIRED": "the broker requires a client certificate "
                            "(monitor.mqtt_certificate and mqtt_private_key)",
    "UNKNOWN_CA": "the broker does not trust the client certificate's CA",
    "BAD_CERTIFICATE": "the broker does not accept the client certificate",
    "CERTIFICATE_UNKNOWN": "the broker does not accept the client certificate",
    "CERTIFICATE_EXPIRED": "the broker says the client certificate has expired",
    "CERTIFICATE_REVOKED": "the broker says the client certificate is revoked",
    "ACCESS_DENIED": "the broker denies access to the client certificate",
}


class _TlsAlert(logging.Handler):
    """Fails a connect in progress when paho logs a TLS alert from the broker (see the
    module docstring): the alert's text becomes the :class:`aiomqtt.MqttError`, through
    aiomqtt's private ``_connected`` future (it has no public hook for this)."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        super().__init__(logging.ERROR)
        self.loop = loop
        self.client: aiomqtt.Client | None = None

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if "ALERT_" not in text or self.client is None:
            return
        fut = getattr(self.client, "_connected", None)

        def fail() -> None:
            if isinstance(fut, asyncio.Future) and not fut.done():
                fut.set_exception(aiomqtt.MqttError(text))

        self.loop.call_soon_threadsafe(fail)


def _client(host: str, port: int, auth: dict) -> aiomqtt.Client:
    """An :class:`aiomqtt.Client` whose connect fails at once on a broker's TLS alert.

    Its logger is an unregistered child of this module's (so that it is freed with the
    client: a registered logger per reconnect would be kept for ever)."""
    handler = _TlsAlert(asyncio.get_running_loop())
    logger = logging.Logger(f"{_log.name}.paho")
    logger.parent = _log
    logger.addHandler(handler)
    client = aiomqtt.Client(host, port, logger=logger, **auth)
    handler.client = client
    return client


def decode_samples(payload: bytes, points) -> dict:
    """The columns of one message as float arrays of equal length.

    Raises
    ------
    DataError
        Not JSON, not an object, a column missing, or columns of different lengths.
    """
    try:
        doc = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise DataError("expected a JSON object of columns")
    names = ["time", *[f"tension_{p}" for p in points], "speed_head", "speed_tail",
             "torque_head", "torque_tail"]
    cols = {}
    for name in names:
        if name not in doc:
            raise DataError(f"column {name!r} is missing")
        try:
            cols[name] = np.atleast_1d(np.asarray(
                [math.nan if v is None else v for v in np.atleast_1d(doc[name]).tolist()],
                dtype=float))
        except (TypeError, ValueError):
            raise DataError(f"column {name!r} is not numbers") from None
    if len({c.size for c in cols.values()}) != 1:
        raise DataError("columns of different lengths")
    t = cols["time"]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataError("time must be finite and increasing")
    return cols


class MqttSource:
    """Samples from an MQTT topic (see the module docstring).

    Parameters
    ----------
    url : str
        ``mqtt://HOST:PORT/TOPIC``.
    points : sequence of int
    rate : float, Hz
    security : MqttSecurity, optional
        Login and TLS (default: anonymous, plain TCP; ``mqtts://`` turns TLS on).
    """

    def __init__(self, url: str, *, points, rate: float,
                 security: MqttSecurity | None = None) -> None:
        self.host, self.port, self.topic = parse_mqtt_url(url)
        self.name = url
        self.points = tuple(int(p) for p in points)
        self.rate = float(rate)
        self.stats = SourceStats()
        self._auth = (security or MqttSecurity()).client_args(tls=url.startswith("mqtts:"))
        self._closed = False
        self._last: float | None = None
        self._lost_at: float | None = None
        #: Set while subscribed to the topic.
        self.subscribed = asyncio.Event()

    def _block(self, payload: bytes, wall: float) -> SourceBlock | None:
        try:
            c = decode_samples(payload, self.points)
        except DataError as exc:
            self.stats.malformed += 1
            _log.warning("MQTT %s: malformed message skipped: %s", self.topic, exc)
            return None
        t = c["time"]
        if self._last is not None and t[0] <= self._last:
            self.stats.malformed += 1
            _log.warning("MQTT %s: time %.6g s not after %.6g s: skipped", self.topic,
                         float(t[0]), self._last)
            return None
        if self._lost_at is not None:
            self.stats.gaps.append((self._lost_at, float(t[0])))
            self._lost_at = None
        self._last = float(t[-1])
        self.stats.samples += t.size
        tension = np.column_stack([c[f"tension_{p}"] for p in self.points])
        data = SensorData(time=t, points=np.array(self.points), tension=tension,
                          speed=np.column_stack([c["speed_head"], c["speed_tail"]]),
                          torque=np.column_stack([c["torque_head"], c["torque_tail"]]))
        return SourceBlock(data=data, wall=np.full(t.size, wall))

    async def blocks(self):
        backoff = _MIN_BACKOFF
        while not self._closed:
            try:
                async with _client(self.host, self.port, self._auth) as client:
                    await client.subscribe(self.topic, qos=1)
                    self.subscribed.set()
                    backoff = _MIN_BACKOFF
                    async for message in client.messages:
                        blk = self._block(message.payload, _time.time())
                        if blk is not None:
                            yield blk
                        if self._closed:
                            return
            except aiomqtt.MqttError as exc:
                self.subscribed.clear()
                if self._closed:
                    return
                why = refusal(exc)
                if why is not None:
                    raise DataError(f"MQTT source {self.host}:{self.port}: refused: {why}") \
                        from None
                if self._lost_at is None:
                    self._lost_at = self._last if self._last is not None else math.nan
                self.stats.reconnects += 1
                _log.warning("MQTT %s:%d: %s; retry in %.2g s", self.host, self.port, exc,
                             backoff)
                await asyncio.sleep(backoff)
                backoff = min(_MAX_BACKOFF, 2 * backoff)

    async def close(self) -> None:
        self._closed = True


def open_mqtt(where: str, *, cfg=None, spec: str = "", **_: object) -> MqttSource:
    if cfg is None:
        raise DataError("the mqtt source needs the conveyor configuration (its sensors)")
    layout = layout_from_config(cfg)
    return MqttSource(spec or f"mqtt:{where}", points=layout.points, rate=layout.rate,
                      security=MqttSecurity.from_config(cfg))


class MqttOutput:
    """Publish snapshots and alarms as JSON under ``PREFIX/`` (see the module docstring).

    :meth:`start` waits up to ``connect_within`` s for the first connection: a broker that
    refuses the login or the TLS handshake is a :class:`DataError` there; one that is not
    up yet is retried in the background.
    """

    name = "mqtt"

    def __init__(self, url: str, *, security: MqttSecurity | None = None,
                 connect_within: float = 5.0) -> None:
        self.host, self.port, self.prefix = parse_mqtt_url(url)
        self._auth = (security or MqttSecurity()).client_args(tls=url.startswith("mqtts:"))
        self.connect_within = float(connect_within)
        self._first: asyncio.Future | None = None
        self._client: aiomqtt.Client | None = None
        self._task = None
        self._latest = None
        self._wake = asyncio.Event()
        self._closed = False
        self.published = 0
        self.reconnects = 0

    async def start(self, monitor) -> None:
        self.monitor = monitor
        self._first = asyncio.get_running_loop().create_future()
        self._task = asyncio.create_task(self._run())
        done, _ = await asyncio.wait({self._first}, timeout=self.connect_within)
        if done and self._first.result() is not None:
            raise DataError(f"MQTT output {self.host}:{self.port}: refused: "
                            f"{self._first.result()}")

    def _connected(self, why: str | None) -> None:
        if self._first is not None and not self._first.done():
            self._first.set_result(why)

    async def _run(self) -> None:
        backoff = _MIN_BACKOFF
        while not self._closed:
            try:
                async with _client(self.host, self.port, self._auth) as client:
                    self._connected(None)
                    backoff = _MIN_BACKOFF
                    while not self._closed:
                        await self._wake.wait()
                        self._wake.clear()
                        snap, self._latest = self._latest, None
                        if snap is None:
                            continue
                        await client.publish(f"{self.prefix}/estimate",
                                             json.dumps(snap.as_dict()), qos=0)
                        await client.publish(f"{self.prefix}/alarms",
                                             json.dumps(self.monitor.alarms.as_list()), qos=0)
                        self.published += 1
            except aiomqtt.MqttError as exc:
                why = refusal(exc)
                if why is not None:
                    _log.error("MQTT output %s:%d: refused: %s", self.host, self.port, why)
                    self._connected(why)
                    return
                self.reconnects += 1
                _log.warning("MQTT output %s:%d: %s; retry in %.2g s", self.host, self.port,
                             exc, backoff)
                await asyncio.sleep(backoff)
                backoff = min(_MAX_BACKOFF, 2 * backoff)

    async def publish(self, snap) -> None:
        self._latest = snap  # the newest wins: the output is decimated, never a backlog
        self._wake.set()

    async def stop(self) -> None:
        # the last snapshot goes out before the connection closes
        for _ in range(50):
            if self._latest is None:
                break
            await asyncio.sleep(0.02)
        self._closed = True
        self._wake.set()
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
