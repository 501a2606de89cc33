"""The page over the real monitoring service: an over-tension alarm reaches the alarm list
within 1 s, a login acknowledges it, a wrong password is refused.

The monitor replays a lumped-plant record of the paper preset at half speed: the chain at
rest for 2 s, then its start; the over-tension limits are set low (1.95 % of the breaking
force, 56.6 kN) so that the start-up transient crosses them, with the page already open.
"""

from __future__ import annotations

import asyncio
import dataclasses
import threading
import time

import numpy as np
import pytest
from pagekit import CHROMIUM, DRIVER, free_port, shot, wait_for

from chaintension.config import load_preset
from chaintension.io.sensors import SensorData, layout_from_config, synthesize
from chaintension.live import Monitor, ReplaySource
from chaintension.live.auth import Users, hash_password
from chaintension.model.chain import build_model
from chaintension.simulation.run import simulate
from chaintension.web.output import WebOutput

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="Debian's chromium and chromium-driver are not installed (.ci/run installs them)")

PASSWORD = "correct horse battery"


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    base = load_preset("paper")
    cfg = base.replace(monitor=dataclasses.replace(
        base.monitor, over_tension_warning=0.0185, over_tension_alarm=0.0195, on_delay=0.05))
    model = build_model(cfg)
    truth = simulate(model, duration=4.0, plant="lumped").to_xarray()
    run = synthesize(truth, layout_from_config(cfg), rng=np.random.default_rng(8))
    rest = synthesize(truth.isel(time=[0] * 2000).assign_coords(time=np.arange(2000) / 1e3),
                      layout_from_config(cfg), rng=np.random.default_rng(9))
    data = SensorData(time=np.concatenate([rest.time, run.time + 2.0]), points=run.points,
                      tension=np.vstack([rest.tension, run.tension]),
                      speed=np.vstack([rest.speed, run.speed]),
                      torque=np.vstack([rest.torque, run.torque]))
    users = Users({"operator": hash_password(PASSWORD, iterations=1000)})
    port = free_port()
    out = WebOutput("127.0.0.1", port)
    raised: dict[str, float] = {}
    mon = Monitor(cfg, ReplaySource(data, speed=0.5, block=cfg.monitor.block), model=model,
                  outputs=[out], users=users, history=tmp_path_factory.mktemp("history"))
    mon.alarms.subscribe(lambda ev: raised.setdefault(ev.name, time.time())
                         if ev.after == "UNACK" else None)
    loops = []

    async def run():
        loops.append(asyncio.get_running_loop())
        await mon.run()

    thread = threading.Thread(target=asyncio.run, args=(run(),), daemon=True)
    thread.start()
    assert wait_for(lambda: out.hub is not None and out.hub.frames > 0, timeout=60)
    yield port, mon, raised
    loops[0].call_soon_threadsafe(mon.stop)
    thread.join(30)


ACK = "return document.querySelector(\"tr[data-id='over_tension'] button.ack\")"


def rows(browser):
    return browser.execute_script(
        "return [...document.querySelectorAll('#alarms tbody tr')].map("
        "r => [r.dataset.id, r.children[1].textContent])")


def test_over_tension_shows_within_a_second_and_is_acknowledged(running, browser, tmp_path):
    port, mon, raised = running
    browser.get(f"http://127.0.0.1:{port}/")
    browser.find_element("id", "tab-alarms").click()
    assert wait_for(lambda: "over_tension" in raised, timeout=30), "the ramp raised no alarm"
    assert wait_for(lambda: any(i == "over_tension" for i, _ in rows(browser)), timeout=5)
    # the page notes when a row first showed (the browser and this test share the clock)
    shown = browser.execute_script("return state.firstSeen['over_tension']") / 1e3
    delay = shown - raised["over_tension"]
    assert 0 <= delay <= 1.0, f"the alarm row came {delay:.2f} s after the alarm"
    assert dict(rows(browser))["over_tension"] == "active unacknowledged"
    shot(browser, "alarms_live", tmp_path)
    # a wrong password is refused and acknowledges nothing
    browser.find_element("id", "user").send_keys("operator")
    browser.find_element("id", "password").send_keys("not the password")
    browser.find_element("id", "login-button").click()
    assert wait_for(lambda: "login refused" in browser.find_element("id", "login-state").text)
    assert browser.execute_script(ACK + ".disabled")
    browser.find_element("id", "password").send_keys(PASSWORD)
    browser.find_element("id", "login-button").click()
    assert wait_for(lambda: "logged in" in browser.find_element("id", "login-state").text)
    assert wait_for(lambda: browser.execute_script(f"return !{ACK[7:]}.disabled"))
    browser.execute_script(ACK[7:] + ".click()")
    assert wait_for(lambda: "ack: done" in browser.find_element("id", "login-state").text)
    # the book logged the acknowledgement by the logged-in user (the alarm may be raised
    # again afterwards by the start-up's next peak: that is a new alarm)
    acked = [e for e in mon.alarms.events if e.name == "over_tension"
             and e.before in ("UNACK", "RTNUN") and e.after in ("ACKED", "NORMAL")]
    assert acked and acked[0].state.acked_by == "operator"
    browser.find_element("id", "tab-face").click()
    time.sleep(0.5)
    shot(browser, "face_live", tmp_path)
