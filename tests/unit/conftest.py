"""Fixtures shared by the unit tests: the paper preset and its full model (built once)."""

from __future__ import annotations

import pytest

from chaintension.config import load_preset
from chaintension.model.chain import build_model


@pytest.fixture(scope="session")
def cfg():
    """The ``paper`` preset (modules may define their own ``cfg``)."""
    return load_preset("paper")


@pytest.fixture(scope="session")
def full(cfg):
    """The full-resolution model of ``cfg``."""
    return build_model(cfg)
