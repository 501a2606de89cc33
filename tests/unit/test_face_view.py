"""The face view's geometry and its static figure (``plot --face-at``)."""

from __future__ import annotations

import numpy as np
import pytest

import chaintension as ct
from chaintension.cli import main
from chaintension.errors import DataError
from chaintension.model.face import face_distance


def test_both_strands_run_from_the_head_to_the_tail(full, cfg):
    t = full.table
    face = face_distance(t.contact_position, t.contact_strand)
    length = cfg.conveyor.centre_distance
    for strand in ("return", "carrying"):
        x = face[t.contact_strand == strand]
        assert x.min() == pytest.approx(0.0) and x.max() == pytest.approx(length, rel=0.02)
    # the head end of the return strand is contact 0, of the carrying strand the last one
    assert face[0] == 0.0 and face[-1] == pytest.approx(0.0)


def test_face_distance_errors():
    with pytest.raises(DataError, match="1-D arrays of one length"):
        face_distance([0.0, 1.0], ["return"])
    with pytest.raises(DataError, match="strand 'tail'"):
        face_distance([0.0, 1.0], ["return", "tail"])


def test_plot_face_at_writes_the_report_figure(tmp_path):
    cfg = ct.load_preset("paper")
    model = ct.build_model(cfg)
    truth = ct.simulate(model, duration=0.3).to_xarray()
    data = ct.synthesize(truth, ct.layout_from_config(cfg), rng=np.random.default_rng(2))
    est = ct.estimate_from_data(model, data).to_xarray()
    est.to_netcdf(tmp_path / "e.nc")
    out = tmp_path / "face.png"
    assert main(["plot", str(tmp_path / "e.nc"), "--face-at", "0.2", "--out", str(out)]) == 0
    assert out.stat().st_size > 20_000

    import matplotlib

    matplotlib.use("Agg")
    from chaintension.plot import face_figure

    fig = face_figure(est, time=0.2)
    carrying = fig.axes[0]
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any(t.startswith("max ") for t in texts)
    assert any("above the scale: warning" in t for t in texts)  # 25 % is far above the chain
    assert carrying.get_title(loc="left") == "carrying strand"
