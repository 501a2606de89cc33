"""The study report's sentences come from its table and agree with it (study.report)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import xarray as xr

from chaintension.study.paper import TABLE_COLUMNS, StudyResult, StudySettings
from chaintension.study.report import findings


def _truth(n=146):
    t = np.linspace(0, 5, 51)
    pos = np.arange(n) * 0.16
    ten = 50e3 + 100 * pos[None, :] + 0 * t[:, None]
    strand = np.where(np.arange(n) <= 72, "return", "carrying")
    return xr.Dataset({"tension": (("time", "contact_point"), ten)},
                      coords={"time": t, "contact_point": np.arange(n),
                              "position": ("contact_point", pos),
                              "strand": ("contact_point", strand)})


def _result(rows):
    tab = pd.DataFrame([{c: r.get(c, 1.0) for c in TABLE_COLUMNS} for r in rows],
                       columns=TABLE_COLUMNS)
    return StudyResult(table=tab, truth=_truth(), estimates={},
                       settings=StudySettings(I0s=tuple(sorted({r["I0"] for r in rows}))),
                       wall_s=1.0)


def _row(i0, method, *, cost, design=0.5, cover=0.95, skill=0.1, faults=0, wins=10):
    return {"I0": i0, "method": method, "rms_N": 1000.0 + i0, "run_s_per_sim_s": cost,
            "design_s": design, "coverage_2sigma": cover, "skill": skill,
            "faults_flagged": faults, "baseline_wins": wins, "baseline_rms_N": 1200.0}


def test_sentences_follow_the_numbers():
    res = _result([_row(1, "lumped", cost=0.016, cover=0.97, skill=0.2, wins=3),
                   _row(5, "lumped", cost=0.019, cover=0.80, skill=-0.1, wins=90),
                   _row(7, "lumped", cost=0.023, design=0.01, cover=0.66, skill=0.05,
                        wins=40)])
    text = "\n".join(findings(res))
    assert "Lumping factors studied: I0 = 1, 5, 7." in text
    # the cost rises: it must not say it falls, and no fault was flagged, so none is blamed
    assert "estimation cost rises from 0.016 to 0.023" in text
    assert "falls from 0.016" not in text and "fault monitor flagged" not in text
    assert "design time falls from 0.500 s to 0.010 s" in text
    assert "not repeated" in text
    assert "below 0.90 (the band too narrow for the error) at I0 = 5, 7: 0.80, 0.66" in text
    assert "skill 1 - RMS/RMS_baseline -0.10 to 0.20" in text
    assert "the observer beats it at I0 = 1, 7 and not at I0 = 5" in text
    assert "better at 3 to 90 of 146 contact points" in text


def test_a_flagged_fault_is_named_only_where_it_happened():
    res = _result([_row(1, "modal", cost=0.010), _row(2, "modal", cost=0.030, faults=1),
                   _row(3, "modal", cost=0.040)])
    text = "\n".join(findings(res))
    assert "fault monitor flagged channels at I0 = 2," in text
    res = _result([_row(1, "modal", cost=0.050), _row(2, "modal", cost=0.030, faults=2)])
    text = "\n".join(findings(res))
    assert "cost falls from 0.050 to 0.030" in text and "fault monitor flagged" not in text
    # the healthy record's flags are said apart, where they were
    assert "modal: the fault monitor flags a channel of the healthy record (a false flag) " \
           "at I0 = 2: 2." in text
    res = _result([_row(1, "cal-modal", cost=0.010), _row(2, "cal-modal", cost=0.030)])
    assert "cal-modal: its sensor check flags no channel of the healthy record at any I0." \
        in "\n".join(findings(res))


def test_every_row_beats_or_loses_to_the_baseline():
    win = "\n".join(findings(_result([_row(1, "lumped", cost=0.01, skill=0.3),
                                      _row(2, "lumped", cost=0.01, skill=0.2)])))
    assert "beats the baseline at every I0" in win and "stays from 0.010 to 0.010" in win
    lose = "\n".join(findings(_result([_row(1, "lumped", cost=0.01, skill=-0.3),
                                       _row(2, "lumped", cost=0.01, skill=0.0)])))
    assert "the baseline beats the observer at every I0" in lose
    assert "below 0.90" not in lose
