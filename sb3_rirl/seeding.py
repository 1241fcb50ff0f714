"""Random-stream helpers shared by the algorithms and the tooling."""

from __future__ import annotations

import random
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch as th

__all__ = ["global_rng_preserved"]


@contextmanager
def global_rng_preserved() -> Iterator[None]:
    """Leaves Python's, numpy's and torch's (CPU) global random states as they were."""
    py_state, np_state = random.getstate(), np.random.get_state()  # noqa: NPY002
    try:
        with th.random.fork_rng(devices=[]):
            yield
    finally:
        random.setstate(py_state)
        np.random.set_state(np_state)  # noqa: NPY002
