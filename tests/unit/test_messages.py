"""Every number in a message is a plain number: error paths given NumPy scalars and arrays
print ``3`` and ``[1, 2]``, never ``np.int64(3)`` or ``array([1, 2])``."""

from __future__ import annotations

import numpy as np
import pytest

from chaintension.errors import ChaintensionError, plain
from chaintension.io.sensors import SensorLayout, equal_interval_points
from chaintension.model.chain import build_model
from chaintension.model.modes import check_count
from chaintension.observe.system import ObserverNoise


@pytest.mark.parametrize("call, shown", [
    (lambda cfg: equal_interval_points(10, np.int64(20)), "q = 20:"),
    (lambda cfg: SensorLayout(points=(1,), rate=np.float64(-1.5)), "rate = -1.5:"),
    (lambda cfg: check_count("count", np.int64(0), 5), "count = 0:"),
    (lambda cfg: build_model(cfg, I0=np.int64(0)), "I0 = 0:"),
    (lambda cfg: ObserverNoise(force=np.float64(-2.0)), "force = -2.0:"),
])
def test_numpy_values_print_as_plain_numbers(cfg, call, shown):
    with pytest.raises(ChaintensionError) as exc:
        call(cfg)
    text = str(exc.value)
    assert shown in text and "np." not in text and "array(" not in text, text


def test_plain():
    assert plain(np.float64(2.5)) == "2.5"
    assert plain([np.int64(1), (np.float32(0.5),)]) == "[1, (0.5,)]"
    assert plain(np.arange(3)) == "[0, 1, 2]"
    assert plain("x") == "'x'"
