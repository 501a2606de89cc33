"""The live service's settings: the ``[monitor]`` section of a conveyor file.

Its keys (:data:`MONITOR_SCHEMA`, constraints as data like every section of
:data:`chaintension.config.SCHEMA`), the frozen :class:`MonitorSpec` and the checks across
its keys (:func:`check_monitor`). :mod:`chaintension.config` parses the section with the
rest of the file and re-exports :class:`MonitorSpec`; the settings live here because they
are one concept (the service's, :mod:`chaintension.live`) and the larger part of the file.
"""

from __future__ import annotations

from dataclasses import dataclass

from ._constraints import _Bool, _Int, _Key, _NodeMap, _OneOf, _Real, _Text
from .errors import ConfigError

__all__ = ["MONITOR_SCHEMA", "MonitorSpec", "check_monitor"]

# the live service (chaintension.live); every key has a default. The plausible ranges
# (found by benchmarks/fuzz_campaign.py: 15 absurd values accepted without a word, a
# lag warning at 0.5 us, a slack level of 1e308 N, a speed fall of 2e5 x nominal)
MONITOR_SCHEMA: dict[str, _Key] = {
    "observer": _Key(_OneOf(("kalman", "kalman-tv", "luenberger")), "kalman"),
    "block": _Key(_Real(gt=0, plausible=(1e-3, 10.0), unit="s"), 0.02),
    "queue_blocks": _Key(_Int(ge=1, plausible=(1, 100_000)), 64),
    "lag_warning": _Key(_Real(gt=0, plausible=(1e-3, 3600.0), unit="s"), 0.5),
    "history_roll": _Key(_Real(gt=0, plausible=(0.1, 30 * 86400.0), unit="s"),
                         3600.0),
    "history_max_mb": _Key(_Real(gt=0, plausible=(0.1, 1e6)), 1000.0),
    "history_retention": _Key(_Real(gt=0, plausible=(60.0, 3650 * 86400.0), unit="s"),
                              7 * 86400.0),
    "history_flush": _Key(_Real(gt=0, plausible=(1e-3, 3600.0), unit="s"), 1.0),
    "history_rate": _Key(_Real(ge=0, plausible=(0.0, 1e5), unit="Hz"), 0.0),
    "publish_rate": _Key(_Real(gt=0, plausible=(0.01, 1e4), unit="Hz"), 10.0),
    "host": _Key(_Text(nonempty=True), "127.0.0.1"),
    "users_file": _Key(_Text(), ""),
    "over_tension_warning": _Key(_Real(gt=0, plausible=(0.01, 1.0)), 0.25),
    "over_tension_alarm": _Key(_Real(gt=0, plausible=(0.01, 1.0)), 0.4),
    "slack_tension": _Key(_Real(ge=0, plausible=(0.0, 1e7), unit="N"), 2000.0),
    "break_drop": _Key(_Real(gt=0, lt=1), 0.5),
    "break_speed_difference": _Key(_Real(gt=0, plausible=(1e-3, 50.0), unit="rad/s"),
                                   0.1),
    "jam_torque_rise": _Key(_Real(gt=0, plausible=(0.01, 10.0)), 0.5),
    "jam_speed_fall": _Key(_Real(gt=0, plausible=(1e-4, 1.0)), 0.005),
    "heap_resistance_rise": _Key(_Real(gt=0, plausible=(0.01, 100.0)), 0.3),
    "heap_window": _Key(_Real(gt=0, plausible=(1e-5, 600.0), unit="s"), 1.0),
    "heap_torque_rise": _Key(_Real(gt=0, plausible=(0.001, 10.0)), 0.1),
    "pretension_low": _Key(_Real(gt=0, lt=1, plausible=(0.1, 0.99)), 0.8),
    "pretension_high": _Key(_Real(gt=1, plausible=(1.01, 10.0)), 1.2),
    "pretension_window": _Key(_Real(gt=0, plausible=(1e-5, 3600.0), unit="s"), 10.0),
    "pretension_horizon": _Key(_Real(ge=0, plausible=(0.0, 86400.0), unit="s"), 60.0),
    "imbalance_share": _Key(_Real(gt=0, lt=1), 0.3),
    "running_speed": _Key(_Real(gt=0, lt=1, plausible=(0.1, 0.99)), 0.9),
    "settle_time": _Key(_Real(ge=0, plausible=(0.0, 600.0), unit="s"), 4.0),
    "degraded_nis": _Key(_Real(gt=1, plausible=(1.5, 1e4)), 10.0),
    "alarm_window": _Key(_Real(gt=0, plausible=(1e-3, 600.0), unit="s"), 0.2),
    "on_delay": _Key(_Real(ge=0, plausible=(0.0, 600.0), unit="s"), 0.05),
    "off_delay": _Key(_Real(ge=0, plausible=(0.0, 3600.0), unit="s"), 1.0),
    "deadband": _Key(_Real(ge=0, lt=1, plausible=(0.0, 0.5)), 0.02),
    # OPC UA security (the output server, the opcua: source, plc) and the PLC's tags
    "opcua_security": _Key(_OneOf(("none", "Basic256Sha256")), "none"),
    "opcua_certificate": _Key(_Text(), ""),
    "opcua_private_key": _Key(_Text(), ""),
    "opcua_trusted": _Key(_Text(), ""),
    "opcua_user": _Key(_Text(), ""),
    "opcua_password_file": _Key(_Text(), ""),
    "opcua_user_certificate": _Key(_Text(), ""),
    "opcua_user_private_key": _Key(_Text(), ""),
    "opcua_user_trusted": _Key(_Text(), ""),
    "opcua_crl": _Key(_Text(), ""),
    "opcua_nodes": _Key(_NodeMap(), ()),
    # MQTT credentials and TLS (the mqtt:// source and publisher)
    "mqtt_user": _Key(_Text(), ""),
    "mqtt_password_file": _Key(_Text(), ""),
    "mqtt_tls": _Key(_Bool(), False),
    "mqtt_ca_file": _Key(_Text(), ""),
    "mqtt_certificate": _Key(_Text(), ""),
    "mqtt_private_key": _Key(_Text(), ""),
}


@dataclass(frozen=True)
class MonitorSpec:
    """The live service's settings (``[monitor]``; :mod:`chaintension.live`).

    Attributes
    ----------
    observer : str
        The estimator's observer (a key of :data:`chaintension.observe.OBSERVERS`).
    block : float, s
        Samples handed to the estimator at a time.
    queue_blocks : int
        Bound of the queue between the source and the estimator, in blocks; a full queue
        holds the source back (never drops) and the lag grows, measured.
    lag_warning : float, s
        Lag (sample time stamp to estimate) above which the service warns.
    history_roll, history_max_mb, history_retention, history_flush : float
        A new history file every ``history_roll`` s of stream or at ``history_max_mb``
        MB; closed files older than ``history_retention`` s are deleted; data are flushed
        to disk at least every ``history_flush`` s.
    history_rate : float, Hz
        Rows per second of the history: each row the mean of ``rate / history_rate``
        samples (a whole number); 0 (the default): every sample. On face-300 at 1 kHz a
        full-resolution history is 81 GB an hour; 100 Hz keeps the estimate's 20 Hz band
        at a tenth of it.
    publish_rate : float, Hz
        Rate of the published snapshots (MQTT, OPC UA).
    host : str
        Address the servers listen on (localhost unless told otherwise).
    users_file : str
        File of ``user:pbkdf2-hash`` lines allowed to acknowledge alarms (empty: nobody).
    over_tension_warning, over_tension_alarm : float
        Shares of the breaking force for the over-tension warning and alarm.
    slack_tension : float, N
        Slack chain below this minimum link tension.
    break_drop : float
        Chain break: the maximum measured tension falls below this share of its value
        ``alarm_window`` earlier and below the pretension (a closed loop's largest
        tension is at least its mean; a jam's spike relaxing is not a break), while ...
    break_speed_difference : float, rad/s
        ... the head and tail encoders differ by more than this (equal sprockets).
    jam_torque_rise, jam_speed_fall : float
        Jam or stall: over ``alarm_window`` the drive torque rises by this share of the
        rated torque while the speed falls by this share of the nominal speed (a droop
        drive of 2 % rated slip falls 1 % at a rise of half its rated torque; a torque
        rise without a fall of speed is a commanded acceleration, no jam).
    heap_resistance_rise, heap_window, heap_torque_rise : float, -, s, -
        Coal heap (a load step): a strand's estimated resistance multiplier (averaged over
        a pocket of rotation) rises by this within ``heap_window`` s while the drives'
        summed torque (likewise averaged) rises by ``heap_torque_rise`` of the rated
        torque (the drives take the added resistance up; a new split of the load between
        head and tail moves the estimate's strands but not the sum), and no jam was
        raised within ``heap_window``.
    pretension_low, pretension_high, pretension_window, pretension_horizon : float
        Pretension band, shares of the running pretension (the estimate's mean over the
        first ``pretension_window`` s after the alarms arm, not the configured rest
        value): the estimated pretension, its linear trend over the last
        ``pretension_window`` s carried ``pretension_horizon`` s ahead, below
        ``pretension_low`` (a take-up losing pressure) or above ``pretension_high``.
    imbalance_share : float
        Load-sharing imbalance: ``|T_head - T_tail| / (|T_head| + |T_tail|)`` of the
        torques averaged over one pocket period of sprocket rotation, above this.
    running_speed, settle_time : float, -, s
        The alarms that judge a change against the running state (``coal_heap``,
        ``load_imbalance``, the pretension band) arm once the measured sprocket speed has
        stayed above ``running_speed`` times the nominal speed for ``settle_time`` s (the
        start-up ramp and the estimate's own convergence from its initial state are not
        events); the pretension band's reference is then learned over
        ``pretension_window``.
    degraded_nis : float
        Estimator degraded: the mean normalised innovation squared over ``alarm_window``
        above this (1 when the filter's model holds).
    alarm_window : float, s
    on_delay, off_delay : float, s
        An alarm condition must hold this long to raise, and be gone this long to clear.
    deadband : float
        Share of the limit the value must come back past to clear.
    opcua_security : str
        ``"none"`` or ``"Basic256Sha256"``: then the OPC UA servers (``--publish
        opc.tcp://``, ``plc``) offer only a Basic256Sha256 SignAndEncrypt endpoint and the
        ``opcua:`` source connects with it.
    opcua_certificate, opcua_private_key : str
        This application's certificate and private key (PEM or DER files; needed with a
        security policy).
    opcua_trusted : str
        A directory of trusted certificates (PEM or DER): a peer's certificate must be one
        of them or signed by one (empty: any peer certificate, still encrypted).
    opcua_user, opcua_password_file : str
        The user the ``opcua:`` source logs in to the PLC as, and a file whose first line
        is the password (a file so that the conveyor file and its printouts hold no
        secret). The servers accept the users of ``users_file`` and then refuse anonymous
        sessions.
    opcua_user_certificate, opcua_user_private_key : str
        Log the ``opcua:`` source in by certificate (an X509 user identity, PEM or DER
        files; it may be the application certificate) instead of a password (``ack``
        logs in by user name and password: acknowledging is an operator's act).
    opcua_user_trusted : str
        A directory of certificates (PEM or DER) whose holders, or whose CAs' holders, the
        servers let log in by certificate (empty: no login by certificate); with it
        anonymous sessions are refused.
    opcua_crl : str
        A directory of certificate revocation lists (PEM or DER) of the issuers in
        ``opcua_trusted`` and ``opcua_user_trusted``; the certificates they list are
        refused, for the secure channel and for a login (empty: no revocation list).
    opcua_nodes : tuple of (str, str)
        The PLC's node ids by tag (``time``, ``tension_<point>``, ``speed_head``,
        ``speed_tail``, ``torque_head``, ``torque_tail``, ``end_of_run``), e.g.
        ``speed_head = "ns=3;s=AFC.Drive1.Speed"``; a tag not listed is
        ``nsu=urn:chaintension:plc;s=PLC.<tag>`` (what ``chaintension plc`` serves).
    mqtt_user, mqtt_password_file : str
        MQTT user name and a file whose first line is its password.
    mqtt_tls : bool
        Connect to the broker over TLS.
    mqtt_ca_file, mqtt_certificate, mqtt_private_key : str
        The CA file that signs the broker's certificate (empty: the system's), and a client
        certificate and key where the broker asks for one (PEM files).
    """

    observer: str = "kalman"
    block: float = 0.02
    queue_blocks: int = 64
    lag_warning: float = 0.5
    history_roll: float = 3600.0
    history_max_mb: float = 1000.0
    history_retention: float = 7 * 86400.0
    history_flush: float = 1.0
    history_rate: float = 0.0
    publish_rate: float = 10.0
    host: str = "127.0.0.1"
    users_file: str = ""
    over_tension_warning: float = 0.25
    over_tension_alarm: float = 0.4
    slack_tension: float = 2000.0
    break_drop: float = 0.5
    break_speed_difference: float = 0.1
    jam_torque_rise: float = 0.5
    jam_speed_fall: float = 0.005
    heap_resistance_rise: float = 0.3
    heap_window: float = 1.0
    heap_torque_rise: float = 0.1
    pretension_low: float = 0.8
    pretension_high: float = 1.2
    pretension_window: float = 10.0
    pretension_horizon: float = 60.0
    imbalance_share: float = 0.3
    running_speed: float = 0.9
    settle_time: float = 4.0
    degraded_nis: float = 10.0
    alarm_window: float = 0.2
    on_delay: float = 0.05
    off_delay: float = 1.0
    deadband: float = 0.02
    opcua_security: str = "none"
    opcua_certificate: str = ""
    opcua_private_key: str = ""
    opcua_trusted: str = ""
    opcua_user: str = ""
    opcua_password_file: str = ""
    opcua_user_certificate: str = ""
    opcua_user_private_key: str = ""
    opcua_user_trusted: str = ""
    opcua_crl: str = ""
    opcua_nodes: tuple[tuple[str, str], ...] = ()
    mqtt_user: str = ""
    mqtt_password_file: str = ""
    mqtt_tls: bool = False
    mqtt_ca_file: str = ""
    mqtt_certificate: str = ""
    mqtt_private_key: str = ""


def check_monitor(mon: MonitorSpec, rate: float) -> None:
    """The checks across ``[monitor]``'s keys and the sensor ``rate`` (Hz).

    Raises
    ------
    ConfigError
        One line naming the key.
    """
    if mon.over_tension_warning >= mon.over_tension_alarm:
        raise ConfigError(f"monitor.over_tension_warning = {mon.over_tension_warning!r}: "
                          f"expected less than monitor.over_tension_alarm = "
                          f"{mon.over_tension_alarm!r}")
    if mon.over_tension_alarm >= 1:
        raise ConfigError(f"monitor.over_tension_alarm = {mon.over_tension_alarm!r}: expected "
                          "a share of the breaking force < 1")
    if mon.history_rate > 0:
        n = rate / mon.history_rate
        if n < 1 or abs(n - round(n)) > 1e-9 * n:
            raise ConfigError(f"monitor.history_rate = {mon.history_rate!r}: expected the "
                              f"sensor rate ({rate:g} Hz) divided by a whole "
                              "number, or 0 for every sample")
    for key in ("alarm_window", "heap_window", "pretension_window"):
        if getattr(mon, key) < 1 / rate:
            raise ConfigError(f"monitor.{key} = {getattr(mon, key)!r}: expected at least one "
                              f"sample interval ({1 / rate:g} s)")
    _check_security(mon)

def _check_security(mon: MonitorSpec) -> None:
    """The security keys of ``[monitor]`` that need each other (files are read where used)."""
    if mon.opcua_security != "none":
        for key in ("opcua_certificate", "opcua_private_key"):
            if not getattr(mon, key):
                raise ConfigError(f"monitor.opcua_security = {mon.opcua_security!r} needs "
                                  f"monitor.{key} (a PEM or DER file)")
    if bool(mon.opcua_certificate) != bool(mon.opcua_private_key):
        raise ConfigError("monitor.opcua_certificate and monitor.opcua_private_key: expected "
                          "both or neither")
    if bool(mon.opcua_user_certificate) != bool(mon.opcua_user_private_key):
        raise ConfigError("monitor.opcua_user_certificate and monitor.opcua_user_private_key: "
                          "expected both or neither")
    if mon.opcua_crl and mon.opcua_security == "none":
        raise ConfigError("monitor.opcua_crl needs monitor.opcua_security = 'Basic256Sha256' "
                          "(without a policy no certificate is checked)")
    if mon.opcua_crl and not (mon.opcua_trusted or mon.opcua_user_trusted):
        raise ConfigError("monitor.opcua_crl needs monitor.opcua_trusted or "
                          "monitor.opcua_user_trusted (the issuers whose lists it holds)")
    for key in ("opcua_user_certificate", "opcua_user_trusted"):
        if getattr(mon, key) and mon.opcua_security == "none":
            raise ConfigError(f"monitor.{key} needs monitor.opcua_security = "
                              "'Basic256Sha256' (a login by certificate signs the server's "
                              "certificate)")
    if mon.opcua_user_certificate and mon.opcua_user:
        raise ConfigError("monitor.opcua_user and monitor.opcua_user_certificate: expected one "
                          "login (a password or a certificate), not both")
    for proto in ("opcua", "mqtt"):
        user, pw = getattr(mon, f"{proto}_user"), getattr(mon, f"{proto}_password_file")
        if bool(user) != bool(pw):
            raise ConfigError(f"monitor.{proto}_user and monitor.{proto}_password_file: "
                              "expected both or neither")
    if bool(mon.mqtt_certificate) != bool(mon.mqtt_private_key):
        raise ConfigError("monitor.mqtt_certificate and monitor.mqtt_private_key: expected "
                          "both or neither")
    tls_files = [k for k in ("mqtt_ca_file", "mqtt_certificate") if getattr(mon, k)]
    if tls_files and not mon.mqtt_tls:
        raise ConfigError(f"monitor.{tls_files[0]} is set but monitor.mqtt_tls = false: "
                          "expected mqtt_tls = true")

