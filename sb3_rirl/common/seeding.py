"""Random-stream helpers shared by the algorithms and the tooling."""

from __future__ import annotations

import random
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch as th

__all__ = ["derive_seed", "global_rng_preserved"]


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


def derive_seed(seed: int | None, tag: int, stream: int) -> int:
    """A 32-bit seed for the random stream ``stream`` of the component ``tag``, derived from the model's
    ``seed`` (``None``: fresh entropy). Each component (discriminator, behaviour cloning) has its own tag,
    so its streams never overlap the others' or the host algorithm's."""
    entropy = None if seed is None else [int(seed) % 2**32, tag, stream]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])
