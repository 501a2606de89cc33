"""The page in a real browser: Debian's headless Chromium driven by Selenium.

The server is the real one (uvicorn on a free localhost port) fed with a real estimate
played back at real time. ``CHAINTENSION_SCREENSHOTS=docs/figures`` also writes the
screenshots the README shows.
"""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest
from pagekit import CHROMIUM, DRIVER, free_port, shot, wait_for

import chaintension as ct
from chaintension.live.auth import Users, hash_password
from chaintension.web import (
    Hub,
    Sessions,
    create_app,
    face_layout,
    history_files,
    publish_history,
    serve,
)

pytestmark = pytest.mark.skipif(
    CHROMIUM is None or DRIVER is None,
    reason="Debian's chromium and chromium-driver are not installed (.ci/run installs them)")

PASSWORD = "correct horse battery"


class Server:
    """uvicorn and a history player in a thread of their own, stopped at the end."""

    def __init__(self, app_factory):
        self.port = free_port()
        self.loop = None
        self.ready = threading.Event()
        self.factory = app_factory
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None

    def _run(self):
        try:
            asyncio.run(self._main())  # closes the loop cleanly when the tasks end
        except asyncio.CancelledError:
            pass
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
            self.ready.set()

    async def _main(self):
        self.loop = asyncio.get_running_loop()
        app, producer, self.hub = self.factory()
        started = asyncio.Event()
        self.tasks = [asyncio.create_task(serve(app, "127.0.0.1", self.port, started=started)),
                      asyncio.create_task(producer)]
        await started.wait()
        self.ready.set()
        await asyncio.gather(*self.tasks)

    def __enter__(self):
        self.thread.start()
        assert self.ready.wait(30), "the page's server did not start"
        if self.error:
            raise self.error
        return self

    def __exit__(self, *exc):
        def stop():
            self.hub.close()  # the pages' feeds end first, then the server and the player
            self.loop.call_later(0.1, lambda: [t.cancel() for t in self.tasks])

        self.loop.call_soon_threadsafe(stop)
        self.thread.join(15)


@pytest.fixture(scope="module")
def history(tmp_path_factory):
    cfg = ct.load_preset("paper")
    model = ct.build_model(cfg)
    truth = ct.simulate(model, duration=3.0).to_xarray()
    data = ct.synthesize(truth, ct.layout_from_config(cfg), rng=np.random.default_rng(5))
    ds = ct.estimate_from_data(model, data).to_xarray()
    folder = tmp_path_factory.mktemp("history")
    ds.to_netcdf(folder / "estimate-000.nc")
    return cfg, ds, folder


@pytest.fixture(scope="module")
def server(history):
    cfg, ds, folder = history

    def factory():
        pts = [int(p) for p in ds["sensor_point"].values if p >= 0]
        lay = face_layout(ds["position"].values, ds["strand"].values,
                          ds["contact_point"].values, sensor_points=pts,
                          breaking_force=cfg.chain.breaking_force,
                          levels={"warning": 0.03, "alarm": 0.05}, name=cfg.name)
        hub = Hub(lay, rate_hz=12)
        sessions = Sessions(Users({"operator": hash_password(PASSWORD, iterations=1000)}))
        app = create_app(hub, sessions=sessions, history=folder)
        return app, publish_history(hub, history_files(folder), 0.0, 3.0, speed=0.5,
                                    loop=True), hub

    with Server(factory) as s:
        yield s


@pytest.fixture
def page(server, browser):
    """The page freshly loaded, with its first frames in (console drained before)."""
    browser.get_log("browser")
    browser.get(f"http://127.0.0.1:{server.port}/")
    assert wait_for(lambda: frames(browser) > 3), "no frame reached the page"
    return browser


def frames(driver) -> int:
    return int(driver.execute_script("return Number(document.body.dataset.frames || 0)"))


def test_the_face_view_loads_without_errors_and_updates_ten_times_a_second(page, tmp_path):
    browser = page
    n0, t0 = frames(browser), time.monotonic()
    time.sleep(3.0)
    rate = (frames(browser) - n0) / (time.monotonic() - t0)
    assert rate >= 10.0, f"{rate:.1f} updates per second"
    assert "max " in browser.find_element("id", "maxline").text
    assert len(browser.find_elements("css selector", "#face-carrying canvas")) == 1
    assert len(browser.find_elements("css selector", "#face-return canvas")) == 1
    severe = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert severe == []
    assert shot(browser, "face", tmp_path).stat().st_size > 20_000


def test_a_clicked_link_is_followed_in_the_trends(page, tmp_path):
    browser = page
    from selenium.webdriver.common.action_chains import ActionChains

    over = browser.find_element("css selector", "#face-carrying .u-over")
    ActionChains(browser).move_to_element_with_offset(over, 60, 0).click().perform()
    browser.find_element("id", "tab-trends").click()
    assert wait_for(lambda: "contact points" in browser.find_element("id", "watched").text)
    # two seconds of trend (the replay restarts every 6 s, and so do the trends)
    assert wait_for(lambda: browser.execute_script(
        "return state.trend.links[state.watch[0]].filter(v => v !== null).length") > 20,
        timeout=10)
    shot(browser, "trends", tmp_path)


def test_a_wrong_password_is_refused_and_the_right_one_accepted(page, tmp_path):
    browser = page
    browser.find_element("id", "tab-alarms").click()
    browser.find_element("id", "user").send_keys("operator")
    browser.find_element("id", "password").send_keys("wrong")
    browser.find_element("id", "login-button").click()
    state = browser.find_element("id", "login-state")
    assert wait_for(lambda: "login refused" in state.text)
    assert browser.execute_script("return state.token") is None
    browser.find_element("id", "password").send_keys(PASSWORD)
    browser.find_element("id", "login-button").click()
    assert wait_for(lambda: "logged in as operator" in state.text)
    shot(browser, "alarms", tmp_path)


def test_history_is_played_back_in_the_same_views(page):
    browser = page
    browser.find_element("id", "tab-history").click()
    assert wait_for(lambda: "estimate-000.nc" in browser.find_element(
        "id", "history-files").text)
    for field, value in (("hist-start", "1"), ("hist-end", "2"), ("hist-speed", "2")):
        el = browser.find_element("id", field)
        el.clear()
        el.send_keys(value)
    browser.find_element("id", "hist-play").click()
    assert wait_for(lambda: "playing history" in browser.find_element("id", "status").text)
    # (the History view is hidden while the Face view plays: read the text, not what shows)
    assert wait_for(lambda: "end of the window" in browser.find_element(
        "id", "hist-state").get_attribute("textContent"), timeout=15)
    t = browser.execute_script("return state.frame.time")
    assert 1.0 <= t <= 2.0
    browser.find_element("id", "go-live").click()  # the header offers the way back
    assert wait_for(lambda: browser.find_element("id", "status").text == "live")
