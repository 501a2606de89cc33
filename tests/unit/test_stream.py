"""Block-wise simulation (``chaintension.simulation.blocks``) against the in-memory simulator."""

from __future__ import annotations

import dataclasses
import tracemalloc

import numpy as np
import pytest

from chaintension.config import load_preset
from chaintension.errors import DataError, SimulationError
from chaintension.model.chain import build_model
from chaintension.simulation.blocks import (
    ResultWriter,
    block_samples,
    simulate_blocks,
    simulate_to_file,
)
from chaintension.simulation.integrate import integrate_blocks
from chaintension.simulation.plants import make_plant
from chaintension.simulation.run import read_result, sample_times, simulate


@pytest.fixture(scope="module")
def paper():
    return build_model(load_preset("paper"))


def _gather(blocks):
    starts, tension, states, times = [], [], [], []
    for b in blocks:
        starts.append(b.start)
        tension.append(b.outputs.tension.copy())
        states.append(b.states.copy())
        times.append(b.time.copy())
    return starts, np.concatenate(times), np.concatenate(tension), np.concatenate(states)


@pytest.mark.parametrize(("plant", "solver", "block", "rtol"), [
    ("linear", "rk4", 37, 0.0),        # restarted blocks: bit-identical for rk4
    ("lumped", "rk4", 1, 0.0),
    ("linear", "modal", 37, 1e-12),    # its own block form: the same products
    ("linear", "modal", 1000, 1e-12),  # one block longer than the run
    ("linear", "exact", 64, 1e-10),
    ("lumped", "bdf", 100, 1e-4),      # restarts its step control: agrees to rtol
])
def test_blocks_equal_the_in_memory_run(paper, plant, solver, block, rtol):
    whole = simulate(paper, duration=0.3, plant=plant, solver=solver)
    starts, t, tension, states = _gather(simulate_blocks(
        paper, duration=0.3, plant=plant, solver=solver, block=block))
    assert starts == list(range(0, whole.time.size, block))
    np.testing.assert_array_equal(t, whole.time)
    span = np.ptp(whole.outputs.tension)
    np.testing.assert_allclose(tension, whole.outputs.tension, rtol=0, atol=rtol * 1e4 * span)
    if rtol == 0.0:
        np.testing.assert_array_equal(states, whole.states)


def test_streamed_file_equals_the_in_memory_file(paper, tmp_path):
    whole = simulate(paper, duration=0.2, plant="lumped", solver="rk4")
    whole.write(tmp_path / "whole.nc")
    summary = simulate_to_file(paper, tmp_path / "streamed.nc", duration=0.2,
                               plant="lumped", solver="rk4", block=23)
    a, b = read_result(tmp_path / "whole.nc"), read_result(summary.path)
    assert not list(tmp_path.glob("streamed.nc.*"))
    assert set(a.variables) == set(b.variables)
    assert set(a.attrs) == set(b.attrs)
    for name in a.variables:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    for name in set(a.attrs) - {"wall_time_s"}:
        assert a.attrs[name] == b.attrs[name], name
    assert summary.samples == whole.time.size
    np.testing.assert_array_equal(summary.tension_max, whole.outputs.tension.max(axis=0))
    np.testing.assert_array_equal(summary.tension_min, whole.outputs.tension.min(axis=0))


def test_prototype_extras_stream(paper, tmp_path):
    """The prototype's (time, joint) outputs go through the writer too."""
    whole = simulate(paper, duration=0.02, plant="prototype").to_xarray()
    out = simulate_to_file(paper, tmp_path / "p.nc", duration=0.02, plant="prototype",
                           block=7)
    streamed = read_result(out.path)
    for name in ("joint_x", "contact_force_y", "tension"):
        np.testing.assert_allclose(streamed[name].values, whole[name].values,
                                   rtol=1e-9, atol=1e-9, err_msg=name)


def test_memory_is_bounded_by_the_block_not_the_duration(paper):
    """20 s at 1 kHz of the paper loop: 20,001 samples x 3 x 146 numbers = 70 MB in memory;
    the blocks never hold more than a few blocks' worth."""
    block = 500
    per_block = block * 3 * paper.n * 8
    tracemalloc.start()
    try:
        peak_max = 0.0
        for blk in simulate_blocks(paper, duration=20.0, plant="linear", solver="modal",
                                   block=block):
            peak_max = np.maximum(peak_max, blk.outputs.tension.max())
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    whole_run = 20_001 * 3 * paper.n * 8
    assert peak < 4 * per_block + 4e6 < whole_run / 5  # measured: 3.4 MB
    assert np.isfinite(peak_max)


def test_block_samples_follows_the_budget():
    assert block_samples(2 * 16000) == 31
    assert block_samples(2 * 146) == 3424
    assert block_samples(10**9) == 1


@pytest.mark.parametrize("block", [0, -3, 2.5])
def test_bad_block_is_refused_at_the_call(paper, block):
    plant = make_plant("linear", paper)
    with pytest.raises(SimulationError, match="block"):
        integrate_blocks(plant, sample_times(0.1, 1000.0), solver="rk4", block=block)


def test_modal_on_a_nonlinear_plant_fails_at_the_call(paper):
    with pytest.raises(SimulationError, match="needs a linear plant"):
        simulate_blocks(paper, duration=0.1, plant="lumped", solver="modal")


def test_too_large_rk4_step_fails_at_the_call(paper):
    with pytest.raises(SimulationError, match="stability bound"):
        simulate_blocks(paper, duration=0.1, plant="linear", solver="rk4", step=1e-2)


def test_unknown_solver_fails_at_the_call(paper):
    with pytest.raises(SimulationError, match="unknown solver"):
        simulate_blocks(paper, duration=0.1, plant="linear", solver="euler")


def test_failed_run_leaves_only_a_partial_file(paper, tmp_path, monkeypatch):
    """A solve that fails mid-run keeps the samples so far in its unique ``.partial``
    file, never a file under the final name."""
    plant_outputs = []

    def failing_blocks(*args, **kwargs):
        blocks = simulate_blocks(*args, **kwargs)

        def gen():
            for k, b in enumerate(blocks):
                if k == 2:
                    raise SimulationError("rk4: the solution blew up")
                plant_outputs.append(b.time.size)
                yield b
        return gen()

    monkeypatch.setattr("chaintension.simulation.blocks.simulate_blocks", failing_blocks)
    path = tmp_path / "run.nc"
    with pytest.raises(SimulationError, match="blew up"):
        simulate_to_file(paper, path, duration=0.1, plant="linear", solver="rk4", block=20)
    assert not path.exists()
    (partial,) = tmp_path.glob("run.nc.*.partial")
    assert not list(tmp_path.glob("run.nc.lock"))
    import netCDF4
    with netCDF4.Dataset(partial) as nc:
        assert nc.dimensions["time"].size == sum(plant_outputs) == 40


def test_writer_without_samples_is_an_error(paper, tmp_path):
    writer = ResultWriter(tmp_path / "none.nc", paper, plant="linear", solver="rk4")
    with pytest.raises(DataError, match="no samples"):
        writer.close()


def test_single_precision_file_rounds_to_float32(paper, tmp_path):
    whole = simulate(paper, duration=0.1, plant="linear", solver="rk4")
    out = simulate_to_file(paper, tmp_path / "s.nc", duration=0.1, plant="linear",
                           solver="rk4", precision="single")
    ds = read_result(out.path)
    assert ds["tension"].dtype == np.float32
    assert ds["time"].dtype == np.float64  # coordinates keep full precision
    np.testing.assert_array_equal(ds["tension"].values,
                                  whole.outputs.tension.astype(np.float32))
    np.testing.assert_array_equal(ds["tension_max"].values, whole.outputs.tension.max(0))


def test_unknown_precision_is_refused_before_simulating(paper, tmp_path):
    with pytest.raises(DataError, match="precision = 'half'"):
        simulate_to_file(paper, tmp_path / "h.nc", duration=0.1, precision="half")
    with pytest.raises(DataError, match="precision"):
        ResultWriter(tmp_path / "h.nc", paper, plant="linear", solver="rk4",
                     precision="quad")
    assert not list(tmp_path.iterdir())


def test_cli_simulate_streams_and_reports_the_envelope(tmp_path, capsys):
    from chaintension.cli import main

    out = tmp_path / "run.nc"
    rc = main(["simulate", "--preset", "paper", "--duration", "0.05", "--plant", "linear",
               "--out", str(out), "--precision", "single", "--quiet"])
    stdout, _ = capsys.readouterr()
    assert rc == 0
    assert "51 samples x 146 contact points" in stdout and "kN" in stdout
    assert read_result(out)["tension"].dtype == np.float32
    rc = main(["simulate", "--preset", "paper", "--duration", "0.05", "--out", str(out),
               "--precision", "half"])
    _, err = capsys.readouterr()
    assert rc == 2 and err.count("\n") == 1 and "precision" in err


def _small_loop(mode: str):
    """A 54-joint loop (20 links a strand, 7 pockets) with a short start-up ramp, so that
    the drives are past their ramp at most block boundaries of a 0.12 s run."""
    cfg = load_preset("paper")
    cfg = cfg.replace(conveyor=dataclasses.replace(cfg.conveyor, centre_distance=20 * 0.152),
                      drive=dataclasses.replace(cfg.drive, mode=mode, ramp_time=0.04))
    return build_model(cfg)


def _schedule(t: float) -> np.ndarray:
    return np.array([1500.0 + 400.0 * np.sin(30.0 * t), 900.0])


#: Every plant with every drive mode it accepts (a torque schedule is a torque drive).
PLANT_MODES = [("linear", "droop"), ("linear", "torque"), ("linear", "schedule"),
               ("lumped", "droop"), ("lumped", "torque"), ("lumped", "schedule"),
               ("prototype", "droop"), ("prototype", "torque"), ("prototype", "schedule"),
               ("prototype", "speed"), ("multibody", "droop"), ("multibody", "torque"),
               ("multibody", "schedule"), ("multibody", "speed")]


@pytest.mark.parametrize(("plant", "mode"), PLANT_MODES)
def test_blocks_equal_the_in_memory_run_for_every_plant_and_drive(plant, mode):
    """Block-wise (what ``chaintension simulate`` runs) equals the run in memory, sample for
    sample, across 7 block boundaries, for every plant and drive mode: the drives' references
    are functions of absolute time anchored once, not at each block."""
    model = _small_loop("droop" if mode == "schedule" else mode)
    torque = _schedule if mode == "schedule" else None
    kw = {"duration": 0.12, "plant": plant, "solver": "rk4", "torque": torque}
    whole = simulate(model, **kw)
    blocks = [(b.start, b.time.copy(), b.outputs.tension.copy(), b.states.copy(),
               b.outputs.torque.copy()) for b in simulate_blocks(model, block=17, **kw)]
    starts, t, tension, states, torques = zip(*blocks)
    t, tension, states, torques = map(np.concatenate, (t, tension, states, torques))
    assert list(starts) == list(range(0, 121, 17))
    np.testing.assert_array_equal(t, whole.time)
    scale = np.max(np.abs(whole.outputs.tension))
    np.testing.assert_allclose(tension, whole.outputs.tension, rtol=0, atol=1e-12 * scale)
    # each state to 1e-12 of its own range (the positions grow, the velocities do not)
    ref = np.maximum(np.max(np.abs(whole.states), axis=0), 1e-300)
    worst = float(np.max(np.abs(states - whole.states) / ref))
    assert worst <= 1e-12, f"state off by {worst:.3g} of its range"
    np.testing.assert_allclose(torques, whole.outputs.torque, rtol=0,
                               atol=1e-12 * np.max(np.abs(whole.outputs.torque)))
