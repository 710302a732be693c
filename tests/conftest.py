"""Fixtures shared by the test files (the helpers they use are in ``helpers.py``)."""

from __future__ import annotations

import pytest

from helpers import synthetic_demos
from sdsef.data.demos import Demonstrations


@pytest.fixture
def demos2d() -> Demonstrations:
    return synthetic_demos(2)
