"""What the OPC UA parts share: namespaces, tag names, time stamps, the server's set-up.

The PLC (:mod:`.plc`) serves each sensor channel as one array variable holding the latest
block of samples, all of a block's variables written with the same source time stamp, and
``time`` (the samples' times on the PLC's clock, s) with them. Tag node ids are
``ns=<urn:chaintension:plc>;s=PLC.<tag>`` unless the node map of the ``[monitor]``
section (``opcua_nodes``, tag -> node id) says otherwise; :func:`split_node_id` reads its
entries.
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime

from ..errors import DataError

PLC_NAMESPACE = "urn:chaintension:plc"
MONITOR_NAMESPACE = "urn:chaintension:monitor"
#: Node id prefix of the PLC's tags within its namespace.
PLC_PREFIX = "PLC."

# asyncua logs every connection at INFO and some recoverable conditions at WARNING
for _name in ("asyncua", "asyncua.server", "asyncua.client"):
    logging.getLogger(_name).setLevel(logging.ERROR)


def tags(points) -> list[str]:
    """The PLC's tags for tension sensors at ``points``, in the sensor table's order."""
    return ["time", *[f"tension_{int(p)}" for p in points], "speed_head", "speed_tail",
            "torque_head", "torque_tail"]


def split_node_id(text: str) -> tuple[str | None, int, str]:
    """A node id's string form -> ``(namespace URI or None, namespace index, identifier)``.

    ``"nsu=urn:x;s=A"`` -> ``("urn:x", 0, "s=A")`` (the index is the server's, looked up by
    the caller); ``"ns=3;i=7"`` -> ``(None, 3, "i=7")``; ``"s=A"`` -> ``(None, 0, "s=A")``.
    The configuration has checked the syntax.
    """
    head, sep, rest = text.partition(";")
    if sep and head.startswith("nsu="):
        return head[4:], 0, rest
    if sep and head.startswith("ns="):
        return None, int(head[3:]), rest
    return None, 0, text


def to_datetime(wall: float) -> datetime:
    return datetime.fromtimestamp(float(wall), UTC)


def to_wall(stamp) -> float:
    """An OPC UA ``DateTime`` (naive UTC or aware) as ``time.time()`` seconds."""
    if stamp is None:
        raise DataError("OPC UA value without a source time stamp")
    if stamp.tzinfo is None:
        stamp = stamp.replace(tzinfo=UTC)
    return stamp.timestamp()


def parse_endpoint(url: str, *, default_port: int = 4840) -> tuple[str, int]:
    """``opc.tcp://HOST:PORT[/path]`` -> ``(host, port)``.

    Raises
    ------
    DataError
        Not an ``opc.tcp://`` URL, or a bad port.
    """
    if not url.startswith("opc.tcp://"):
        raise DataError(f"OPC UA endpoint {url!r}: expected opc.tcp://HOST:PORT")
    rest = url[len("opc.tcp://"):].split("/", 1)[0]
    host, sep, port = rest.rpartition(":")
    if not sep:
        host, port = rest, str(default_port)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise DataError(f"OPC UA endpoint {url!r}: expected opc.tcp://HOST:PORT with a port "
                        "in 1..65535")
    return host, int(port)
