"""Design sweeps (``chaintension sweep``): the sweep file's validation, the Dataset, the
resumable cell store, and a real Dask cluster on localhost (a ``dask scheduler`` and two
``dask worker`` processes started here) that loses a worker mid-sweep and loses or
duplicates no cell.

Cells use a short conveyor (12 links per strand) so each takes about a second.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st

from chaintension.cli import main
from chaintension.study.sweep import SCHEDULER_ENV, CellStore, run_sweep
from chaintension.study.sweep_cell import CELL_RESULTS, run_cell
from chaintension.study.sweep_spec import SweepError, load_sweep, sweep_from_toml

pytest.importorskip("distributed")

SHORT = """
[sweep]
preset = "paper"
duration = {duration}
window = [{w0}, {duration}]

[fixed]
"conveyor.centre_distance" = 1.824
"truth.solver" = "{solver}"
"""


def _text(body: str, *, duration: float = 1.2, w0: float = 0.9, solver: str = "exact") -> str:
    return SHORT.format(duration=duration, w0=w0, solver=solver) + body


GRID = _text("""
[grid]
"conveyor.pretension" = [40e3, 60e3]
"estimate.observer" = ["kalman", "luenberger"]
"sensors.tension_points" = [4, 6]
""").replace('"truth.solver"', '"truth.plant" = "linear"\n"data.drop" = 0.05\n"truth.solver"')


# --------------------------------------------------------------------------- the file
def test_grid_cells_and_their_configuration():
    spec = sweep_from_toml(GRID)
    assert spec.mode == "grid" and spec.shape == (2, 2, 2)
    assert spec.keys == ("conveyor.pretension", "estimate.observer", "sensors.tension_points")
    assert len({c.cell_id for c in spec.cells}) == 8
    c = spec.cells[-1]
    assert c.index == (1, 1, 1)
    assert c.config["conveyor"]["pretension"] == 60e3
    assert c.config["conveyor"]["centre_distance"] == 1.824
    assert c.options["estimate.observer"] == "luenberger"
    assert c.options["truth.plant"] == "linear" and c.options["data.drop"] == 0.05
    # the id is the cell's content, not its place: reordering the grid keeps it
    flipped = GRID.replace("[40e3, 60e3]", "[60e3, 40e3]")
    assert {x.cell_id for x in sweep_from_toml(flipped).cells} == {x.cell_id for x in spec.cells}


def test_list_of_cells():
    spec = sweep_from_toml(_text("""
[[cells]]
"conveyor.pretension" = 40e3
"sprocket.pockets" = 7
[[cells]]
"conveyor.pretension" = 50e3
"sprocket.pockets" = 8
"""))
    assert spec.mode == "list" and spec.shape == (2,)
    assert spec.cells[1].config["sprocket"]["head"]["pockets"] == 8
    assert spec.cells[1].config["sprocket"]["tail"]["pockets"] == 8


@pytest.mark.parametrize("body, pattern", [
    ('[grid]\n"conveyor.pretention" = [1e4]\n',
     r"unknown key 'conveyor.pretention' \(did you mean 'conveyor.pretension'\?\)"),
    ('[grid]\n"estimate.observer" = ["kalmann"]\n',
     r"cell \(estimate.observer = 'kalmann'\): estimate.observer = 'kalmann': expected one of"),
    ('[grid]\n"conveyor.pretension" = [4e4, -1.0]\n',
     r"cell \(conveyor.pretension = -1.0\): conveyor.pretension = -1.0: expected a number > 0"),
    ('[grid]\n"conveyor.pretension" = [4e4, 4e4]\n', r"values must not repeat"),
    ('[grid]\n"conveyor.pretension" = 4e4\n', r"expected a non-empty list of values"),
    ('[grid]\n"estimate.I0" = [0]\n', r"estimate.I0 = 0: expected an integer >= 1"),
    ('[grid]\n"data.drop" = [1.0]\n', r"data.drop = 1.0: expected a number < 1"),
    ('[grid]\n"conveyor.pretension" = [4e4]\n[[cells]]\n"estimate.I0" = 1\n',
     r"expected a \[grid\] or a \[\[cells\]\] list \(one of them\)"),
    ('[[cells]]\n"estimate.I0" = 1\n[[cells]]\n"conveyor.pretension" = 4e4\n',
     r"cell 0 does not set 'conveyor.pretension'"),
    ('[gird]\n', r"unknown section \[gird\]"),
    ('[grid\n', r"malformed TOML"),
])
def test_bad_sweep_files(body, pattern):
    with pytest.raises(SweepError, match=pattern):
        sweep_from_toml(_text(body), source="s.toml")


@pytest.mark.parametrize("head, pattern", [
    ('[sweep]\nduration = 1.0\n', r"\[sweep\] needs one of preset"),
    ('[sweep]\npreset = "paper"\nwindow = [2.0, 3.0]\nduration = 1.0\n',
     r"sweep.window = \[2.0, 3.0\]: expected \[start, end\] s"),
    ('[sweep]\npreset = "paper"\nduraton = 1.0\n', r"unknown key sweep.duraton"),
    ('[sweep]\npreset = "papr"\n', r"unknown preset 'papr'"),
    ('[sweep]\nconfig = "none.toml"\n', r"config file not found"),
])
def test_bad_sweep_sections(head, pattern):
    with pytest.raises(SweepError, match=pattern):
        sweep_from_toml(head + '[grid]\n"estimate.I0" = [1]\n', source="s.toml")


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(min_value=1e3, max_value=1e6, allow_nan=False), min_size=1,
                max_size=4, unique=True),
       st.sampled_from(["kalman", "kalman-tv", "luenberger"]))
def test_any_valid_grid_parses_to_its_product(pretensions, observer):
    values = ", ".join(repr(float(p)) for p in pretensions)
    spec = sweep_from_toml(_text(f'[grid]\n"conveyor.pretension" = [{values}]\n'
                                 f'"estimate.observer" = ["{observer}"]\n'))
    assert spec.shape == (len(pretensions), 1)
    assert [c.config["conveyor"]["pretension"] for c in spec.cells] == [
        float(p) for p in pretensions]


@settings(max_examples=15, deadline=None)
@given(st.text(min_size=1, max_size=20).filter(lambda s: '"' not in s and "\\" not in s))
def test_unknown_keys_are_one_line_errors(key):
    try:
        sweep_from_toml(_text(f'[grid]\n"{key}" = [1]\n'))
    except SweepError as exc:
        assert "\n" not in str(exc)


def test_a_failing_cell_is_a_result():
    spec = sweep_from_toml(_text('[grid]\n"sensors.tension_points" = [[0]]\n'
                                 '"estimate.observer" = ["luenberger"]\n'))
    out = run_cell(spec.cells[0])
    assert out["error"] and np.isnan(out["rms_N"])
    assert set(CELL_RESULTS) <= set(out)


def test_sweep_cli_bad_file_is_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(_text('[grid]\n"conveyor.pretention" = [1e4]\n'))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "s.nc")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'conveyor.pretension'" in err
    assert main(["sweep", str(tmp_path / "none.toml"), "--out", "x.nc"]) == 2
    assert "sweep file not found" in capsys.readouterr().err


# --------------------------------------------------------------------------- a real cluster
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask(*args: str) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("dask")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([str(exe), *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env, start_new_session=True)


def _wait_workers(address: str, count: int, timeout: float = 90.0) -> None:
    from distributed import Client

    with Client(address, timeout="30s") as client:
        client.wait_for_workers(count, timeout=timeout)


@pytest.fixture(scope="module")
def cluster():
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [_dask("scheduler", "--host", "127.0.0.1", "--port", str(port),
                   "--dashboard-address", "127.0.0.1:0")]
    try:
        for k in range(2):
            procs.append(_dask("worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                               "--no-nanny", "--no-dashboard", "--dashboard-address",
                               "127.0.0.1:0", "--name", f"w{k}"))
        _wait_workers(address, 2)
        import psutil

        listening = {c.laddr.ip for p in procs
                     for c in psutil.Process(p.pid).net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN}
        assert listening == {"127.0.0.1"}  # nothing listens beyond localhost
        yield address, procs
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                # a worker whose scheduler went first retries it for ~20 s before it
                # exits: a few seconds is enough for a clean stop, then it is killed
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_sweep_on_a_cluster_is_resumable(cluster, tmp_path):
    address, _ = cluster
    spec = sweep_from_toml(GRID)
    out = tmp_path / "sweep.nc"
    first = run_sweep(spec, out, scheduler=address, progress=False)
    assert first.computed == 8 and first.reused == 0 and first.workers == 2
    ds = xr.open_dataset(out)
    assert ds["rms_N"].dims == spec.keys and ds["rms_N"].shape == (2, 2, 2)
    assert (ds["error"] == "").all()
    assert float(ds["coverage_2sigma"].min()) > 0.5
    # a rerun computes nothing; a lost cell is computed again, alone
    again = run_sweep(spec, out, scheduler=address, progress=False)
    assert again.computed == 0 and again.reused == 8
    xr.testing.assert_identical(again.dataset.drop_attrs(), first.dataset.drop_attrs())
    store = CellStore(out.with_name("sweep.nc.cells"))
    store.path(spec.cells[3].cell_id).unlink()
    third = run_sweep(spec, out, scheduler=address, progress=False)
    assert third.computed == 1 and third.reused == 7
    np.testing.assert_allclose(third.dataset["rms_N"], first.dataset["rms_N"])


def test_environment_variable_names_the_scheduler(cluster, tmp_path, monkeypatch, capsys):
    address, _ = cluster
    f = tmp_path / "s.toml"
    f.write_text(_text('[grid]\n"conveyor.pretension" = [45e3]\n"truth.plant" = ["linear"]\n'))
    monkeypatch.setenv(SCHEDULER_ENV, address)
    assert main(["sweep", str(f), "--out", str(tmp_path / "s.nc"), "--quiet"]) == 0
    assert "1 computed" in capsys.readouterr().out


def test_default_is_a_local_cluster_on_localhost(tmp_path):
    import psutil

    from chaintension.study.sweep import _client

    def listening():
        procs = [psutil.Process(), *psutil.Process().children(recursive=True)]
        return {(c.laddr.ip, c.laddr.port) for p in procs
                for c in p.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}

    before = listening()  # other tests' servers (a browser driver, say) are not the cluster's
    client, local = _client(None, 1)
    try:
        opened = listening() - before
    finally:
        client.close()
        local.close()
    assert opened and {ip for ip, _ in opened} == {"127.0.0.1"}
    spec = sweep_from_toml(_text('[grid]\n"conveyor.pretension" = [45e3]\n'
                                 '"truth.plant" = ["linear"]\n'))
    run = run_sweep(spec, tmp_path / "local.nc", n_workers=1, progress=False)
    assert run.scheduler.startswith("tcp://127.0.0.1:") and run.workers == 1
    assert run.computed == 1 and (run.dataset["error"] == "").all()


def test_a_worker_killed_mid_sweep_loses_and_duplicates_no_cell(cluster, tmp_path):
    """Last in this module: it kills one of the fixture's workers."""
    address, procs = cluster
    body = '[grid]\n"conveyor.pretension" = [40e3, 45e3, 50e3, 55e3, 60e3, 65e3]\n'
    f = tmp_path / "kill.toml"
    f.write_text(_text(body, duration=1.2, solver="bdf"))  # lumped plant, ~1 s a cell
    out = tmp_path / "kill.nc"
    cells = out.with_name("kill.nc.cells")
    run = subprocess.Popen([sys.executable, "-m", "chaintension.cli", "sweep", str(f),
                            "--out", str(out), "--scheduler", address, "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (cells.is_dir() and any(cells.glob("*.json"))):
            assert run.poll() is None, run.communicate()
            time.sleep(0.05)
        done_at_kill = len(list(cells.glob("*.json")))
        os.killpg(procs[1].pid, signal.SIGKILL)  # worker w0, mid-sweep
        procs[1].wait()
        stdout, stderr = run.communicate(timeout=180)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, stderr
    assert done_at_kill < 6
    files = sorted(cells.glob("*.json"))
    assert len(files) == 6 and not list(cells.glob(".*tmp"))
    assert "6 computed" in stdout
    ds = xr.open_dataset(out)
    assert (ds["error"] == "").all() and np.isfinite(ds["rms_N"]).all()
    assert len(set(ds["cell_id"].values.tolist())) == 6
    assert {p.stem for p in files} == set(ds["cell_id"].values.tolist())


def test_the_documented_example_is_valid():
    spec = load_sweep(Path(__file__).parents[2] / "docs" / "sweeps" / "example.toml")
    assert spec.shape == (3, 2, 2)
