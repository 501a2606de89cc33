"""The page's server side: frames, decimation, the hub's bounded queues, logins, routes."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from starlette.testclient import TestClient

import chaintension as ct
from chaintension.errors import ConfigError, DataError
from chaintension.live.auth import Users, hash_password
from chaintension.web import (
    Hub,
    Sample,
    Sessions,
    create_app,
    face_frame,
    face_layout,
    history_files,
    parse_bind,
    window_samples,
)
from chaintension.web.frames import decimation_buckets
from chaintension.web.server import is_loopback


@pytest.fixture(scope="module")
def estimate_ds(tmp_path_factory):
    """A short estimate of the paper preset, written as a history file."""
    cfg = ct.load_preset("paper")
    model = ct.build_model(cfg)
    truth = ct.simulate(model, duration=1.2).to_xarray()
    data = ct.synthesize(truth, ct.layout_from_config(cfg), rng=np.random.default_rng(3))
    ds = ct.estimate_from_data(model, data).to_xarray()
    folder = tmp_path_factory.mktemp("history")
    ds.to_netcdf(folder / "estimate-000.nc")
    return ds, folder, cfg


def layout_of(ds, cfg, max_points=40):
    pts = [int(p) for p in ds["sensor_point"].values if p >= 0]
    return face_layout(ds["position"].values, ds["strand"].values, ds["contact_point"].values,
                       sensor_points=pts, breaking_force=cfg.chain.breaking_force,
                       levels={"warning": 0.3, "alarm": 0.5}, name=cfg.name,
                       max_points=max_points)


def sample_of(ds, i=-1):
    row = ds.isel(time=i)
    return Sample(time=float(row["time"]), tension=row["tension"].values,
                  tension_std=row["tension_std"].values,
                  sensor_fault={"tension_0": True}, speed=(1.0, 2.0), torque=(3.0, 4.0),
                  pretension=5e4, resistance=(1.0, 1.1))


# --------------------------------------------------------------------------- frames
def test_the_face_runs_from_the_head_to_the_tail_on_both_strands(estimate_ds):
    ds, _, cfg = estimate_ds
    lay = layout_of(ds, cfg, max_points=10_000)
    length = cfg.conveyor.centre_distance
    for strand in ("carrying", "return"):
        x = lay.face_m[lay.columns[strand]]
        assert np.all(np.diff(x) > 0)
        assert x[0] == pytest.approx(0.0, abs=1e-9)
        assert x[-1] == pytest.approx(length, rel=0.02)
    assert {s["strand"] for s in lay.sensors} == {"carrying", "return"}


def test_decimation_keeps_the_maximum_the_band_and_every_sensor(estimate_ds):
    ds, _, cfg = estimate_ds
    lay = layout_of(ds, cfg, max_points=7)
    s = sample_of(ds)
    f = face_frame(lay, s)
    t = s.tension
    assert f["max"]["kN"] == pytest.approx(t.max() / 1e3, abs=1e-3)
    assert f["min"]["kN"] == pytest.approx(t.min() / 1e3, abs=1e-3)
    assert f["max"]["share"] == pytest.approx(t.max() / cfg.chain.breaking_force)
    for strand in ("carrying", "return"):
        cols = lay.columns[strand]
        sent = f[strand]
        sensors = [x["point"] for x in lay.sensors if x["strand"] == strand]
        assert len(sent["tension"]) <= 7 + len(sensors)
        assert set(sensors) <= set(sent["point"])
        assert max(sent["tension"]) == pytest.approx(t[cols].max() / 1e3, abs=1e-3)
        assert max(sent["upper"]) == pytest.approx((t + 2 * s.tension_std)[cols].max() / 1e3,
                                                   abs=1e-3)
        assert min(sent["lower"]) == pytest.approx((t - 2 * s.tension_std)[cols].min() / 1e3,
                                                   abs=1e-3)
        assert np.all(np.diff(sent["face_m"]) >= 0)
    assert f["sensors"] == {"tension_0": True}
    assert f["pretension_kN"] == pytest.approx(50.0)


def test_a_frame_of_the_wrong_size_is_refused(estimate_ds):
    ds, _, cfg = estimate_ds
    lay = layout_of(ds, cfg)
    with pytest.raises(DataError, match="a sample of 3 tensions for a layout of 146"):
        face_frame(lay, Sample(time=0.0, tension=np.ones(3), tension_std=np.ones(3)))


def test_layout_errors():
    with pytest.raises(DataError, match="1-D of one length"):
        face_layout(np.zeros(3), np.array(["return"] * 2), np.arange(3), breaking_force=1.0)
    with pytest.raises(DataError, match="strand 'head'"):
        face_layout(np.zeros(2), np.array(["return", "head"]), np.arange(2), breaking_force=1.0)
    with pytest.raises(DataError, match="max_points = 0"):
        decimation_buckets(5, 0)


@settings(max_examples=60, deadline=None)
@given(count=st.integers(0, 500), max_points=st.integers(1, 100))
def test_buckets_cover_every_link_once_in_order(count, max_points):
    b = decimation_buckets(count, max_points)
    assert len(b) <= max_points
    flat = np.concatenate(b) if b else np.array([], dtype=int)
    assert flat.tolist() == list(range(count))


# --------------------------------------------------------------------------- hub
def test_a_slow_client_loses_its_oldest_frames_and_a_stuck_one_is_closed(estimate_ds):
    ds, _, cfg = estimate_ds
    now = [0.0]

    async def run():
        hub = Hub(layout_of(ds, cfg), rate_hz=10, queue_size=3, stall_s=1.0,
                  clock=lambda: now[0])
        fast, slow = hub.connect(), hub.connect()
        built = 0
        for k in range(40):
            now[0] = 0.05 * k  # 20 samples per second offered, 10 frames per second built
            built += hub.publish(sample_of(ds, k))
            while not fast.queue.empty():
                fast.queue.get_nowait()
        return hub, fast, slow, built

    hub, fast, slow, built = asyncio.run(run())
    assert built == 20
    assert fast.dropped == 0
    assert slow.queue.qsize() == 3 and slow.dropped == 17  # memory: at most 3 frames
    assert slow.closed.is_set() and not fast.closed.is_set()


def test_watched_links_come_at_full_resolution(estimate_ds):
    ds, _, cfg = estimate_ds

    async def run():
        hub = Hub(layout_of(ds, cfg, max_points=5))
        c = hub.connect()
        assert hub.set_watch(c, [40, 40, 9999, "7"]) == (40, 7)
        hub.publish(sample_of(ds))
        return hub.personalise(c, c.queue.get_nowait())

    f = asyncio.run(run())
    row = ds.isel(time=-1)
    assert f["watch"]["40"][0] == pytest.approx(float(row["tension"][40]) / 1e3, abs=1e-3)
    assert f["watch"]["7"][1] == pytest.approx(float(row["tension_std"][7]) / 1e3, abs=1e-3)


def test_hub_settings_are_checked(estimate_ds):
    ds, _, cfg = estimate_ds
    with pytest.raises(DataError, match="rate_hz = 0"):
        Hub(layout_of(ds, cfg), rate_hz=0)
    with pytest.raises(DataError, match="queue_size = 0"):
        Hub(layout_of(ds, cfg), queue_size=0)
    with pytest.raises(DataError, match="watch: expected a list"):
        Hub(layout_of(ds, cfg)).set_watch(None, 5)


# --------------------------------------------------------------------------- auth
def test_sessions_expire_and_never_show_secrets():
    now = [0.0]
    s = Sessions(Users({"op": hash_password("pw", iterations=1000)}), ttl_s=10,
                 clock=lambda: now[0])
    assert s.login("op", "wrong") is None and s.login("nobody", "pw") is None
    token = s.login("op", "pw")
    assert s.user_of(token) == "op" and s.user_of("forged") is None
    assert "pbkdf2" not in repr(s) and token not in repr(s)
    now[0] = 11.0
    assert s.user_of(token) is None
    with pytest.raises(ConfigError, match="ttl_s = 0"):
        Sessions(Users({}), ttl_s=0)


@settings(max_examples=80, deadline=None)
@given(st.text(max_size=30))
def test_parse_bind_accepts_host_port_or_says_why(text):
    try:
        host, port = parse_bind(text)
    except ConfigError as exc:
        assert "--http" in str(exc) and "\n" not in str(exc)
    else:
        assert host and 0 <= port <= 65535


def test_bind_defaults_to_loopback():
    assert parse_bind("127.0.0.1:8000") == ("127.0.0.1", 8000)
    assert parse_bind("[::1]:9") == ("::1", 9)
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.0.0.1")


# --------------------------------------------------------------------------- routes
class Board:
    """The smallest alarm board the page's routes can drive (the engine's API)."""

    def __init__(self):
        self.items = {"overtension": {"id": "overtension", "state": "active unacknowledged"}}

    def list(self):
        return list(self.items.values())

    def acknowledge(self, alarm_id, user):
        a = self.items[alarm_id]
        a["state"], a["by"] = "active acknowledged", user
        return a

    def shelve(self, alarm_id, user, seconds):
        a = self.items[alarm_id]
        a["state"], a["shelved_s"] = "shelved", seconds
        return a


@pytest.fixture
def client(estimate_ds):
    ds, folder, cfg = estimate_ds
    hub = Hub(layout_of(ds, cfg))
    sessions = Sessions(Users({"operator": hash_password("correct horse", iterations=1000)}))
    app = create_app(hub, sessions=sessions, alarms=Board(), history=folder)
    with TestClient(app) as c:
        yield c, hub


def test_state_changes_need_a_login(client):
    c, _ = client
    assert c.post("/api/alarms/overtension/ack").status_code == 401
    assert c.post("/api/alarms/overtension/ack",
                  headers={"Authorization": "Bearer forged"}).status_code == 401
    r = c.post("/api/login", json={"user": "operator", "password": "wrong"})
    assert r.status_code == 401 and "token" not in r.json()
    r = c.post("/api/login", json={"user": "operator", "password": "correct horse"})
    token = r.json()["token"]
    auth = {"Authorization": f"Bearer {token}"}
    r = c.post("/api/alarms/overtension/ack", headers=auth)
    assert r.status_code == 200 and r.json()["alarm"]["state"] == "active acknowledged"
    assert r.json()["alarm"]["by"] == "operator"
    assert c.post("/api/alarms/nope/ack", headers=auth).status_code == 404
    assert c.post("/api/alarms/overtension/shelve", headers=auth,
                  json={"minutes": -1}).status_code == 400
    r = c.post("/api/alarms/overtension/shelve", headers=auth, json={"minutes": 30})
    assert r.json()["alarm"]["shelved_s"] == 1800
    assert c.post("/api/login", content=b"not json").status_code == 400


def test_repeated_wrong_logins_are_refused_for_a_while(client):
    c, _ = client
    codes = [c.post("/api/login", json={"user": "operator", "password": "x"}).status_code
             for _ in range(7)]
    assert codes[:5] == [401] * 5 and codes[5:] == [429, 429]


def test_the_page_and_its_files_are_served_from_the_package(client):
    c, _ = client
    r = c.get("/")
    assert r.status_code == 200 and "uPlot.iife.min.js" in r.text
    assert "default-src 'self'" in r.headers["content-security-policy"]
    assert c.get("/static/uPlot.iife.min.js").status_code == 200
    assert c.get("/static/app.js").status_code == 200


def test_the_live_feed_sends_the_layout_then_frames(client, estimate_ds):
    c, hub = client
    ds, _, _ = estimate_ds
    with c.websocket_connect("/ws") as ws:
        layout = ws.receive_json()
        assert layout["type"] == "layout" and layout["breaking_force_kN"] == 2900.0
        ws.send_json({"type": "watch", "points": [40]})
        ws.send_text("not json")  # ignored
        hub.publish(sample_of(ds), force=True)
        frame = ws.receive_json()
        assert frame["type"] == "frame" and frame["alarms"][0]["id"] == "overtension"
    assert hub.stats()["clients"] == 0  # the closed client is gone


def test_history_is_listed_and_played_back(client, estimate_ds):
    c, _ = client
    files = c.get("/api/history").json()["files"]
    assert files[0]["name"] == "estimate-000.nc" and files[0]["end"] == pytest.approx(1.2)
    with c.websocket_connect("/ws/history?start=0.2&end=0.5&speed=1") as ws:
        assert ws.receive_json()["playback"] is True
        times = []
        while (m := ws.receive_json())["type"] == "frame":
            times.append(m["time"])
        assert m["type"] == "end"
    # one frame per 0.1 s of stream time at speed 1 and 10 frames per second
    assert times[0] == pytest.approx(0.2) and times[-1] <= 0.5 + 1e-9
    assert np.diff(times) == pytest.approx(0.1, abs=1.5e-3) and len(times) >= 3
    with c.websocket_connect("/ws/history?start=5&end=1") as ws:
        assert "START < END" in ws.receive_json()["error"]


def test_history_windows_are_checked(estimate_ds):
    _, folder, _ = estimate_ds
    files = history_files(folder)
    with pytest.raises(DataError, match="no history between 50 s and 60 s"):
        list(window_samples(files, 50, 60, interval=0.1))
    with pytest.raises(DataError, match="interval 0"):
        list(window_samples(files, 0, 1, interval=0))
    with pytest.raises(DataError, match="does not exist"):
        history_files(folder / "missing")
