"""Safe output (``chaintension.io.output``): nothing lost, no file that looks complete and
is not, checked before the work; the library API and every command, with real processes
killed and real full or read-only file systems (small tmpfs mounts where the test may
mount one)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import netCDF4
import numpy as np
import pytest

from chaintension.cli import main
from chaintension.errors import ChaintensionError, OutputError
from chaintension.io.output import AtomicOutput, check_folder, check_output, write_atomic


def run(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(rc, err, *fragments) -> None:
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.startswith("chaintension: error: ") and err.count("\n") == 1, err
    for f in fragments:
        assert f in err, (f, err)


def leftovers(folder: Path, name: str) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(name + "."))


# ------------------------------------------------------------------ mounts (root only)
def _mount(target: Path, options: str) -> bool:
    if os.geteuid() != 0:
        return False
    target.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
                       capture_output=True)
    return r.returncode == 0


def _umount(target: Path) -> None:
    subprocess.run(["umount", "-l", str(target)], capture_output=True)


@pytest.fixture
def full_disk(tmp_path):
    """A 40 KiB tmpfs: files larger than that hit ENOSPC for real."""
    mnt = tmp_path / "full"
    if not _mount(mnt, "size=40k"):
        pytest.skip("cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN): the "
                    "full-disk cases are not run")
    yield mnt
    _umount(mnt)


@pytest.fixture
def read_only(tmp_path):
    """A folder no file can be created in: a read-only tmpfs as root (root ignores
    permission bits), else a folder without write permission."""
    mnt = tmp_path / "ro"
    if os.geteuid() == 0:
        if not _mount(mnt, "size=64k"):
            pytest.skip("root, but cannot mount a tmpfs: no folder is read-only for root")
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
        yield mnt
        _umount(mnt)
    else:
        mnt.mkdir()
        mnt.chmod(0o555)
        yield mnt
        mnt.chmod(0o755)


# ------------------------------------------------------------------ a small run to read
@pytest.fixture(scope="module")
def run_nc(tmp_path_factory):
    """0.3 s of the paper preset (lumped plant) and its sensor table."""
    folder = tmp_path_factory.mktemp("out")
    assert main(["simulate", "--preset", "paper", "--duration", "0.3", "--quiet",
                 "--out", str(folder / "run.nc")]) == 0
    assert main(["sensors", str(folder / "run.nc"), "--out", str(folder / "s.csv")]) == 0
    return folder / "run.nc", folder / "s.csv"


# ------------------------------------------------------------------ the library API
@pytest.mark.parametrize("bad, match", [
    ("", "the path is empty"),
    ("   ", "the path is empty"),
])
def test_check_output_refuses_an_empty_path(bad, match):
    with pytest.raises(OutputError, match=match):
        check_output(bad)


def test_check_output_refuses_a_directory_a_path_under_a_file_and_an_input(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_output(tmp_path)
    (tmp_path / "f.txt").write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output(tmp_path / "f.txt" / "deeper" / "x.nc")
    with pytest.raises(OutputError, match="also an input"):
        check_output(tmp_path / "f.txt", inputs=[tmp_path / "." / "f.txt"])
    os.symlink(tmp_path / "f.txt", tmp_path / "link.txt")
    with pytest.raises(OutputError, match="also an input"):
        check_output(tmp_path / "link.txt", inputs=[tmp_path / "f.txt"])
    assert check_output(tmp_path / "new" / "x.nc", inputs=[tmp_path / "f.txt"]).name == "x.nc"
    assert not (tmp_path / "new").exists()  # a check touches nothing


def test_commit_renames_and_drops_the_old_file(tmp_path):
    p = tmp_path / "r.txt"
    p.write_text("old")
    with AtomicOutput(p) as out:
        assert not p.exists()  # moved aside: never an old file under the new name
        assert out.replaced is not None and out.replaced.read_text() == "old"
        assert out.partial.name.startswith("r.txt.") and out.partial.suffix == ".partial"
        out.partial.write_text("new")
    assert p.read_text() == "new"
    assert leftovers(tmp_path, "r.txt") == []


def test_a_failure_puts_the_old_file_back_and_removes_the_partial(tmp_path):
    p = tmp_path / "r.txt"
    p.write_text("old")
    with pytest.raises(ZeroDivisionError):
        with AtomicOutput(p) as out:
            out.partial.write_text("half")
            raise ZeroDivisionError
    assert p.read_text() == "old"
    assert leftovers(tmp_path, "r.txt") == []


def test_partial_names_are_unique_and_a_second_writer_is_refused(tmp_path):
    p = tmp_path / "r.nc"
    first = AtomicOutput(p)
    with pytest.raises(OutputError, match="being written by another run"):
        AtomicOutput(p)
    first.partial.write_text("1")
    first.commit()
    second = AtomicOutput(p)  # the lock went with the first writer
    assert second.partial != first.partial
    second.abort()
    assert p.read_text() == "1"


def test_write_atomic_and_check_folder(tmp_path):
    assert write_atomic(tmp_path / "a" / "b.txt", lambda q: q.write_text("x")).read_text() \
        == "x"
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_folder(tmp_path / "a" / "b.txt")
    with pytest.raises(OutputError, match="the path is empty"):
        check_folder("")


def test_read_only_folder_is_refused_before_anything(read_only):
    with pytest.raises(OutputError, match="cannot write in"):
        AtomicOutput(read_only / "x.nc")
    with pytest.raises(OutputError, match="cannot write there"):
        check_folder(read_only)


def test_full_disk_is_one_error_and_nothing_is_left(full_disk):
    with pytest.raises(OutputError, match="no space left on the device.*partial file was "
                                          "removed"):
        write_atomic(full_disk / "big.bin", lambda q: q.write_bytes(b"0" * 400_000))
    assert list(full_disk.iterdir()) == []


# ------------------------------------------------------------------ every command
@pytest.mark.parametrize("argv", [
    ["simulate", "--preset", "paper", "--duration", "100", "--quiet", "--out", "{out}"],
    ["sensors", "{run}", "--out", "{out}"],
    ["estimate", "--preset", "paper", "--data", "{csv}", "--out", "{out}", "--quiet"],
    ["plot", "{run}", "--out", "{out}"],
    ["reproduce", "--duration", "100", "--quiet", "--out", "{out}"],
    ["simulate", "--preset", "paper", "--duration", "100", "--quiet", "--out", "{ok}",
     "--plot", "{out}"],
    ["estimate", "--preset", "paper", "--data", "{csv}", "--out", "{ok}", "--tune-noise",
     "--tuning-plot", "{out}"],
], ids=["simulate", "sensors", "estimate", "plot", "reproduce", "simulate-plot",
        "tuning-plot"])
@pytest.mark.parametrize("where, fragment", [
    ("dir", "is a directory"), ("empty", "the path is empty"),
    ("under_file", "is a file, not a folder"), ("read_only", "cannot write"),
])
def test_output_problems_are_one_line_before_the_work(argv, where, fragment, run_nc,
                                                      tmp_path, capsys, request):
    run_file, csv = run_nc
    (tmp_path / "a_file").write_text("x")
    name = {"sensors": "x.csv", "plot": "x.png"}.get(argv[0], "x.png" if "{ok}" in argv
                                                      else "x.nc")
    if where == "read_only":
        out = request.getfixturevalue("read_only") / name
    else:
        out = {"dir": tmp_path, "empty": "", "under_file": tmp_path / "a_file" / name}[where]
    if argv[0] == "reproduce" and where == "dir":
        pytest.skip("reproduce writes into a folder: a directory is what it wants")
    argv = [a.format(out=out, run=run_file, csv=csv, ok=tmp_path / "ok.nc") for a in argv]
    t0 = time.perf_counter()
    rc, _, err = run(capsys, *argv)
    one_line_error(rc, err, fragment)
    assert time.perf_counter() - t0 < 5, "the check must come before the work"
    assert not (tmp_path / "ok.nc").exists()


def test_estimate_refuses_to_overwrite_its_input(run_nc, capsys):
    _, csv = run_nc
    before = csv.read_bytes()
    rc, _, err = run(capsys, "estimate", "--preset", "paper", "--data", csv, "--out", csv)
    one_line_error(rc, err, "also an input")
    assert csv.read_bytes() == before


def test_sensors_refuses_to_overwrite_its_run(run_nc, capsys, tmp_path):
    run_file, _ = run_nc
    rc, _, err = run(capsys, "sensors", run_file, "--out", run_file)
    one_line_error(rc, err)  # the suffix (.nc) or the input: refused either way
    rc, _, err = run(capsys, "plot", run_file, "--out", run_file)
    one_line_error(rc, err, "also an input")


def test_full_disk_during_sensors_and_estimate(full_disk, run_nc, capsys):
    run_file, csv = run_nc
    for argv in (["sensors", run_file, "--out", full_disk / "s.csv"],
                 ["sensors", run_file, "--out", full_disk / "s.parquet"],
                 ["estimate", "--preset", "paper", "--data", csv, "--quiet", "--out",
                  full_disk / "e.nc"]):
        rc, _, err = run(capsys, *argv)
        one_line_error(rc, err, "no space left on the device", "removed")
        assert list(full_disk.iterdir()) == [], argv


def test_full_disk_while_appending_netcdf(full_disk, full):
    """The block-wise writers (simulate, long estimates): HDF5 reports ENOSPC as a
    RuntimeError; it becomes one OutputError and the partial file is removed."""
    from chaintension.simulation.blocks import ResultWriter, SimulationBlock
    from chaintension.simulation.plants import PlantOutputs

    rng = np.random.default_rng(0)
    n, b = full.n, 100
    writer = ResultWriter(full_disk / "r.nc", full, plant="lumped", solver="rk4")
    with pytest.raises(OutputError, match="no space left on the device.*removed"):
        for k in range(50):  # about 2.5 MB of incompressible samples
            o = PlantOutputs(tension=rng.standard_normal((b, n)),
                             velocity=rng.standard_normal((b, n)),
                             speed=rng.standard_normal((b, 2)),
                             torque=rng.standard_normal((b, 2)))
            writer.append(SimulationBlock(start=k * b, time=(k * b + np.arange(b)) / 1e3,
                                          outputs=o, states=np.zeros((b, 2 * n))))
        writer.close()
    assert list(full_disk.iterdir()) == []


def test_sensors_writes_exact_reproducible_tables(run_nc, tmp_path, capsys):
    from chaintension.io.sensors import read_sensor_table

    run_file, _ = run_nc
    for name in ("a.csv", "b.csv", "c.parquet"):
        rc, out, _ = run(capsys, "sensors", run_file, "--out", tmp_path / name, "--drop",
                         "0.1")
        assert rc == 0 and "noise seed 0" in out
    a, b, c = (read_sensor_table(tmp_path / n) for n in ("a.csv", "b.csv", "c.parquet"))
    for x in (b, c):  # the default seed: the same table every time, in both formats
        for f in ("time", "tension", "speed", "torque"):
            np.testing.assert_array_equal(getattr(a, f), getattr(x, f))
    assert np.isnan(a.tension).any()
    rc, _, _ = run(capsys, "sensors", run_file, "--out", tmp_path / "d.csv", "--seed", "7")
    assert not np.array_equal(read_sensor_table(tmp_path / "d.csv").tension, a.tension)


# ------------------------------------------------------------------ real processes killed
def _start(*argv) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "chaintension.cli", *map(str, argv)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_data(folder: Path, name: str, proc: subprocess.Popen, timeout=240.0) -> Path:
    """The partial file, once the run has written its first block into it (a loaded
    machine can take a minute to get there)."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        parts = [p for p in folder.glob(name + ".*.partial") if p.stat().st_size > 0]
        if parts:
            return parts[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("the run never wrote")


def _long_simulate(out: Path) -> subprocess.Popen:
    return _start("simulate", "--preset", "paper", "--duration", "30", "--quiet",
                  "--out", out)


@pytest.mark.slow
def test_killed_or_terminated_simulate_and_two_writers(tmp_path):
    """SIGKILL mid-write: the requested name does not exist (the old result was moved
    aside when the run started, so it cannot pass for the new one). SIGTERM mid-write
    unwinds: the old file is back, the partial (its samples) kept and named. A second run
    on a path being written is refused at its start, and the first is unharmed."""
    killed, termed = tmp_path / "k.nc", tmp_path / "t.nc"
    for p in (killed, termed):
        p.write_bytes(b"previous result")
    procs = {p: _long_simulate(p) for p in (killed, termed)}
    for p, proc in procs.items():
        _wait_for_data(tmp_path, p.name, proc)
    second = _start("simulate", "--preset", "paper", "--duration", "0.2", "--quiet", "--out",
                    termed)
    _, err2 = second.communicate(timeout=240)
    assert second.returncode == 2 and "being written by another run" in err2, err2

    procs[killed].send_signal(signal.SIGKILL)
    procs[killed].communicate(timeout=30)
    assert not killed.exists()
    (aside,) = tmp_path.glob("k.nc.*.old")
    assert aside.read_bytes() == b"previous result"
    assert len(list(tmp_path.glob("k.nc.*.partial"))) == 1

    first = procs[termed]
    assert first.poll() is None
    first.send_signal(signal.SIGTERM)
    _, err = first.communicate(timeout=30)
    assert first.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "terminated" in err
    assert termed.read_bytes() == b"previous result"
    assert not list(tmp_path.glob("t.nc.*.old")) and not (tmp_path / "t.nc.lock").exists()
    (partial,) = tmp_path.glob("t.nc.*.partial")
    with netCDF4.Dataset(partial) as nc:
        assert nc.dimensions["time"].size > 0


@pytest.mark.slow
def test_killed_estimate_leaves_no_file_under_the_name(tmp_path, run_nc):
    """The issue's case: an in-memory estimate killed while it writes left a final .nc full
    of NaN. Now the name appears only when the file is complete."""
    _, csv = run_nc
    out = tmp_path / "e.nc"
    proc = _start("estimate", "--preset", "paper", "--data", csv, "--out", out, "--quiet",
                  "--observer", "kalman-tv")
    t_end = time.monotonic() + 240
    while not list(tmp_path.glob("e.nc.*.partial")) and time.monotonic() < t_end:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    time.sleep(1.0)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    if proc.returncode == 0:  # it finished first: then the file is whole
        with netCDF4.Dataset(out) as nc:
            assert nc.dimensions["time"].size == 301
    else:
        assert proc.returncode == -signal.SIGKILL
        assert not out.exists()


def test_output_error_is_a_chaintension_error():
    assert issubclass(OutputError, ChaintensionError) and issubclass(OutputError, OSError)
