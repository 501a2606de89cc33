"""The Exudyn cross-check's pocket profile (``benchmarks/multibody_exudyn_contact.py``)
is the multibody kernel's wheel surface: every segment checked against the kernel's floor
and flank laws, and a profile moved into the wheel or turned inside out is refused (the
flank arcs once went into the wheel body, leaving Exudyn's wheels without flanks).
With Exudyn installed, both codes' forces agree on the settled loop."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import crosscheck_multibody_exudyn as cc  # noqa: E402

from chaintension import build_model  # noqa: E402
from chaintension.simulation.plants import make_plant  # noqa: E402


def _plant(pockets: int):
    return make_plant("multibody", build_model(cc.case_config(19, pockets, coal=0.0)))


@pytest.mark.parametrize("pockets", [7, 9])
def test_profile_is_the_kernels_wheel(pockets):
    plant = _plant(pockets)
    groups = cc.profile(plant)
    cc._check_profile(plant, groups)
    names = [g[0] for g in groups]
    assert names[0] == "floor" and len(groups[0][1]) == pockets  # one segment a floor
    flank = dict((g[0], g[1]) for g in groups)["flank"]
    lengths = np.hypot(*(flank[:, 2:] - flank[:, :2]).T)
    assert np.ptp(lengths) < 1e-9  # one stiffness fits every chord of the group


@pytest.mark.parametrize("change", ["sunk", "reversed"])
def test_a_wrong_profile_is_refused(change):
    plant = _plant(9)
    groups = cc.profile(plant)
    name, seg, lseg = groups[1]
    if change == "sunk":  # 2 mm into the wheel
        r0 = np.hypot(seg[:, 0], seg[:, 1])[:, None]
        r1 = np.hypot(seg[:, 2], seg[:, 3])[:, None]
        seg = np.concatenate([seg[:, :2] * (1 - 0.002 / r0), seg[:, 2:] * (1 - 0.002 / r1)], 1)
    else:  # the exterior on the left
        seg = seg[:, [2, 3, 0, 1]]
    with pytest.raises(RuntimeError, match="flank, segment"):
        cc._check_profile(plant, [groups[0], (name, seg, lseg)])


def test_both_codes_forces_agree_on_the_settled_loop():
    pytest.importorskip("exudyn")
    plant, z0 = cc.matched_plant(cc.case_config(19, 7, coal=0.0, ramp=0.5))
    row = cc.frozen_state(plant, z0, z0[None, :], np.array([0.0]), [0.0])[0]
    assert row["bearing"] < 1e-3 and row["force"] < 1e-3 and row["moment"] < 1e-3
