"""The alarm state machine (ISA-18.2 states, delays, deadband, shelving), the alarm book's
authentication, and the alarm set's values on hand-made blocks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chaintension.live import alarms as al
from chaintension.live.auth import Users, hash_password, load_users
from chaintension.live.book import AlarmBook

HIGH = al.AlarmSpec("hi", 10.0, on_delay=0.1, off_delay=0.2, deadband=0.1)
LOW = al.AlarmSpec("lo", 10.0, direction="low", on_delay=0.0, off_delay=0.0, deadband=0.1)


def run(spec, values, dt=0.01, st0=None):
    s = st0 or al.initial_state(spec)
    out = []
    for k, v in enumerate(values):
        s = al.step(spec, s, k * dt, v, position=float(k))
        out.append(s)
    return out


def test_raise_after_the_on_delay_and_not_before():
    states = run(HIGH, [11.0] * 20)
    names = [s.state for s in states]
    # on-delay 0.1 s at 0.01 s steps: raised at the 11th sample (t = 0.10)
    assert names[:10] == ["NORMAL"] * 10
    assert names[10] == "UNACK"
    assert states[10].time == pytest.approx(0.10)
    assert states[10].limit == 10.0 and states[10].value == 11.0


def test_a_short_excursion_does_not_raise():
    states = run(HIGH, [11.0] * 5 + [9.0] + [11.0] * 5)
    assert all(s.state == "NORMAL" for s in states)


def test_deadband_keeps_it_active_between_limit_and_band():
    states = run(HIGH, [11.0] * 11 + [9.5] * 50)  # 9.5 is inside the 10 % band (> 9)
    assert states[-1].state == "UNACK" and states[-1].active


def test_off_delay_then_returned_to_normal_unacknowledged():
    states = run(HIGH, [11.0] * 11 + [8.0] * 25)
    names = [s.state for s in states]
    # back below 9 from sample 11; off-delay 0.2 s: cleared at sample 31
    assert names[30] == "UNACK" and names[31] == "RTNUN"
    assert not states[31].active
    # the alarm keeps its raise time, worst value and where it was
    assert states[31].value == 11.0 and states[31].time == pytest.approx(0.10)


def test_acknowledge_paths():
    s = run(HIGH, [11.0] * 12)[-1]
    a = al.acknowledge(s, 0.2, "op")
    assert a.state == "ACKED" and a.acked_by == "op"
    # acknowledged then cleared: normal
    cleared = run(HIGH, [8.0] * 30, st0=a)[-1]
    assert cleared.state == "NORMAL"
    # cleared unacknowledged then acknowledged: normal
    rtn = run(HIGH, [11.0] * 11 + [8.0] * 25)[-1]
    assert al.acknowledge(rtn, 1.0, "op").state == "NORMAL"
    # acknowledging a normal alarm changes nothing
    n = al.initial_state(HIGH)
    assert al.acknowledge(n, 0.0, "op") is n


def test_an_acknowledged_alarm_that_returns_is_unacknowledged_again():
    s = al.acknowledge(run(HIGH, [11.0] * 12)[-1], 0.2, "op")
    s = run(HIGH, [8.0] * 30, st0=s)[-1]
    s = run(HIGH, [12.0] * 12, st0=s)[-1]
    assert s.state == "UNACK" and s.acked_by == ""


def test_low_alarm_and_worst_value_and_position():
    states = run(LOW, [12.0, 9.0, 7.0, 8.0, 10.5, 11.5])
    names = [s.state for s in states]
    assert names == ["NORMAL", "UNACK", "UNACK", "UNACK", "UNACK", "RTNUN"]
    assert states[3].value == 7.0 and states[3].position == 2.0


def test_shelving_suppresses_until_its_end():
    s = al.shelve(run(HIGH, [11.0] * 12)[-1], 0.12, until=0.5)
    assert s.state == "SHELVED" and not s.annunciated
    s2 = s
    for k in range(13, 50):  # t up to 0.49: still shelved although the value is high
        s2 = al.step(HIGH, s2, k * 0.01, 20.0)
    assert s2.state == "SHELVED"
    s3 = s2
    for k in range(50, 70):  # shelving over: judged afresh, on-delay included
        s3 = al.step(HIGH, s3, k * 0.01, 20.0)
    assert s3.state == "UNACK" and s3.time == pytest.approx(0.60)
    assert al.unshelve(s, 0.2).state == "NORMAL"
    with pytest.raises(al.AlarmError, match="is not after"):
        al.shelve(s, 1.0, until=0.5)


def test_nan_is_no_observation():
    s = run(HIGH, [11.0] * 12)[-1]
    assert al.step(HIGH, s, 0.5, math.nan) is s


@pytest.mark.parametrize("kw, match", [
    ({"direction": "up"}, "direction"), ({"on_delay": -1.0}, "on_delay"),
    ({"deadband": math.nan}, "deadband"), ({"limit": math.inf}, "limit"),
    ({"severity": 0}, "severity")])
def test_bad_specs(kw, match):
    base = {"name": "x", "limit": 1.0}
    with pytest.raises(al.AlarmError, match=match):
        al.AlarmSpec(**{**base, **kw})


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 20.0, allow_nan=False), min_size=1, max_size=80),
       st.floats(0.0, 0.05), st.floats(0.0, 0.05), st.floats(0.0, 0.5))
def test_invariants(values, on, off, band):
    spec = al.AlarmSpec("p", 10.0, on_delay=on, off_delay=off, deadband=band)
    s0 = al.initial_state(spec)
    frozen = dataclasses.asdict(s0)
    prev = s0
    for k, v in enumerate(values):
        s = al.step(spec, prev, k * 0.01, v)
        assert s.state in al.STATES
        # the machine never skips a state: NORMAL cannot become ACKED, active iff (UN)ACK
        assert s.active == (s.state in ("UNACK", "ACKED"))
        if prev.state == "NORMAL":
            assert s.state in ("NORMAL", "UNACK")
        if s.state == "UNACK" and prev.state != "UNACK":
            assert spec.past(v)  # raised only on a value past the limit
        if prev.active and not s.active:
            assert spec.back(v)  # cleared only inside the deadband
        prev = s
    assert dataclasses.asdict(s0) == frozen  # pure: the input state is unchanged


# ------------------------------------------------------------------ book and credentials
@pytest.fixture(scope="module")
def users():
    return Users({"op": hash_password("s3cret", iterations=1000)})


def test_book_acknowledge_needs_credentials(users):
    book = AlarmBook({"hi": HIGH}, users)
    t = np.arange(30) * 0.01
    book.update(t, {"hi": (np.full(30, 11.0), np.arange(30.0))})
    assert book.states["hi"].state == "UNACK"
    with pytest.raises(al.AlarmError, match="wrong user name or password"):
        book.acknowledge("hi", "op", "guess")
    with pytest.raises(al.AlarmError, match="wrong user name or password"):
        book.acknowledge("hi", "nobody", "s3cret")
    assert book.states["hi"].state == "UNACK"
    book.acknowledge("hi", "op", "s3cret")
    assert book.states["hi"].state == "ACKED"
    assert [(e.before, e.after) for e in book.events] == [("NORMAL", "UNACK"),
                                                           ("UNACK", "ACKED")]
    with pytest.raises(al.AlarmError, match="unknown alarm 'nope'"):
        book.acknowledge("nope", "op", "s3cret")


def test_book_without_users_refuses_everyone():
    book = AlarmBook({"hi": HIGH}, Users({}))
    with pytest.raises(al.AlarmError, match="wrong user"):
        book.acknowledge("all", "admin", "admin")


def test_book_block_cut_does_not_matter(users):
    rng = np.random.default_rng(3)
    v = 10 + 2 * np.sin(np.arange(400) / 15) + 0.5 * rng.standard_normal(400)
    t = np.arange(400) * 0.01
    a, b = AlarmBook({"hi": HIGH}, users), AlarmBook({"hi": HIGH}, users)
    a.update(t, {"hi": (v, t)})
    for s in range(0, 400, 37):
        b.update(t[s:s + 37], {"hi": (v[s:s + 37], t[s:s + 37])})
    assert [(e.time, e.after) for e in a.events] == [(e.time, e.after) for e in b.events]
    assert len(a.events) >= 4


def test_users_file(tmp_path):
    p = tmp_path / "users"
    p.write_text(f"# operators\nop:{hash_password('pw', iterations=1000)}\n\n")
    u = load_users(p)
    assert u.check("op", "pw") and not u.check("op", "px") and not u.check("x", "pw")
    p.write_text("op:plaintext\n")
    with pytest.raises(al.AlarmError, match="line 1: expected user:pbkdf2_sha256"):
        load_users(p)
    with pytest.raises(al.AlarmError, match="users file"):
        load_users(tmp_path / "missing")
    assert load_users("").hashes == {}
