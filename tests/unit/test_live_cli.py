"""The live commands as a user runs them: ``chaintension plc`` started as a subprocess, a
client reading its tags, SIGTERM stopping it cleanly; ``chaintension ack`` acknowledging an
alarm on a monitor's OPC UA server, authenticated, and refusing a wrong password with one
line and exit code 2."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402
from livekit import free_port  # noqa: E402

from chaintension.cli import main as cli_main  # noqa: E402
from chaintension.config import config_to_toml, load_preset  # noqa: E402
from chaintension.live._opcua import PLC_NAMESPACE  # noqa: E402
from chaintension.live.alarms import AlarmSpec  # noqa: E402
from chaintension.live.auth import Users, hash_password  # noqa: E402
from chaintension.live.book import AlarmBook  # noqa: E402
from chaintension.live.opcua_server import OpcUaOutput  # noqa: E402
from chaintension.model.chain import build_model  # noqa: E402

PASSWORD = "ack-s3cret-livesec"


def small_cfg():
    base = load_preset("paper")
    return base.replace(
        conveyor=dataclasses.replace(base.conveyor, centre_distance=20 * base.chain.pitch),
        sensors=dataclasses.replace(base.sensors, tension_points=3, rate=500.0),
        drive=dataclasses.replace(base.drive, ramp_time=0.2))


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "chaintension.cli", *args]


def test_plc_serves_tags_and_stops_on_sigterm(tmp_path):
    conf = tmp_path / "small.toml"
    conf.write_text(config_to_toml(small_cfg()))
    port = free_port()
    proc = subprocess.Popen(cli("plc", str(conf), "--duration", "1", "--port", str(port),
                                "--linger", "60"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()  # printed once the port is bound
        assert line.startswith(f"plc: serving opc.tcp://127.0.0.1:{port}"), \
            (line, proc.stderr.read() if proc.poll() is not None else "")

        async def read():
            client = Client(f"opc.tcp://127.0.0.1:{port}", timeout=4)
            await client.connect()
            try:
                idx = await client.get_namespace_index(PLC_NAMESPACE)
                node = client.get_node(ua.NodeId("PLC.time", idx))
                rate = await client.get_node(ua.NodeId("PLC.rate", idx)).read_value()
                for _ in range(200):
                    t = await node.read_value()
                    if t:
                        break
                    await asyncio.sleep(0.05)
                speed = await client.get_node(ua.NodeId("PLC.speed_head", idx)).read_value()
                return rate, t, speed
            finally:
                await client.disconnect()

        rate, t, speed = asyncio.run(asyncio.wait_for(read(), 60))
        assert rate == pytest.approx(500.0)
        assert len(t) >= 1 and np.all(np.diff(t) > 0) and len(speed) == len(t)
        t0 = time.perf_counter()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
        took = time.perf_counter() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert "plc: sent" in out and took < 10


class _Stub:
    """What :class:`OpcUaOutput` reads of a monitor: the model, the sensors, the alarms."""

    def __init__(self, cfg, book):
        self.model = build_model(cfg)
        self.design = SimpleNamespace(system=SimpleNamespace(names=("tension_0",)))
        self.alarms = book


def test_ack_from_the_command_line(tmp_path, capsys):
    cfg = small_cfg()
    users = Users({"op": hash_password(PASSWORD, iterations=1000)})
    spec = AlarmSpec("chain_break", 0.5, direction="low", on_delay=0.0, off_delay=0.0,
                     deadband=0.0)
    book = AlarmBook({"chain_break": spec}, users)
    book.update(np.array([1.0, 1.01]), {"chain_break": (np.array([0.1, 0.1]),
                                                        np.array([3.0, 3.0]))})
    assert book.states["chain_break"].state == "UNACK"
    (tmp_path / "pw").write_text(PASSWORD + "\n")
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}

    async def main():
        out = OpcUaOutput(url, users=users)  # anonymous sessions refused
        await out.start(_Stub(cfg, book))
        try:
            async def run(*args, stdin=""):
                p = await asyncio.create_subprocess_exec(
                    *cli("ack", "--server", url, *args), stdin=asyncio.subprocess.PIPE,
                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=env)
                o, e = await p.communicate(stdin.encode())
                return p.returncode, o.decode(), e.decode()

            # a wrong password on stdin and an unknown alarm: in this process (main() in a
            # thread, its own event loop); the right one: the installed command
            loop = asyncio.get_running_loop()
            (tmp_path / "guess").write_text("guess\n")
            wrong = await loop.run_in_executor(None, cli_main, [
                "ack", "--server", url, "--alarm", "chain_break", "--user", "op",
                "--password-file", str(tmp_path / "guess")])
            wrong = (wrong, *capsys.readouterr())
            unknown = await loop.run_in_executor(None, cli_main, [
                "ack", "--server", url, "--alarm", "nope", "--user", "op",
                "--password-file", str(tmp_path / "pw")])
            unknown = (unknown, *capsys.readouterr())
            right = await run("--alarm", "chain_break", "--user", "op", stdin=PASSWORD + "\n")
            return wrong, unknown, right
        finally:
            await out.stop()

    wrong, unknown, right = asyncio.run(asyncio.wait_for(main(), 120))
    rc, out, err = wrong
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert "refused: wrong user name or password" in err and "guess" not in err
    rc, out, err = unknown
    assert rc == 2 and "unknown alarm 'nope'" in err and err.count("\n") == 1, err
    rc, out, err = right
    assert rc == 0, err
    assert out.strip() == "ack: chain_break: ACKED (by op)"
    st = book.states["chain_break"]
    assert st.state == "ACKED" and st.acked_by == "op" and math.isfinite(st.time)
    assert PASSWORD not in out + err
