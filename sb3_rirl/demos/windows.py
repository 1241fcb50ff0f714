"""The one window sampler: random windows of consecutive steps, each inside one episode.

Every sequence batch of the package is cut by it: the discriminator's expert windows (from a
:class:`~sb3_rirl.demos.Demonstrations`) and policy windows (from the rollout buffer), the BC windows and
the DAgger windows (from the last labelled rollouts). The data is laid out as ``episode_starts`` says:
``(T,)`` for steps concatenated in episode order, ``(T, E)`` for a rollout of ``E`` envs, ``(R, T, E)``
for ``R`` such rollouts.

Sampling: each window's first step is drawn uniformly from all ``R * T * E`` steps, independently with
replacement, with one ``rng.integers`` call (the same generator state gives the same windows). A window
runs for ``length`` steps, or until the next episode start or the end of its rollout, whichever is first;
``mask`` is False past that point (``mask[:, 0]`` is always True).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sb3_rirl.common.utils import Observations, map_obs

__all__ = ["Windows", "sample_windows"]


@dataclasses.dataclass(frozen=True)
class Windows:
    """``n`` windows of ``L`` steps: where they are (``rollout``, ``steps``, ``env``) and which steps count.

    :param rollout: ``(n,)`` rollout index of each window (0 for 1-D and 2-D layouts)
    :param steps: ``(n, L)`` step indices, clamped to the last step of the rollout past its end
    :param env: ``(n,)`` env index of each window (0 for the 1-D layout)
    :param mask: ``(n, L)`` bool, True on the window's own steps
    :param first_starts: ``(n,)`` whether each window's first step begins an episode
    :param ndim: the layout of the data, 1 ``(T,)``, 2 ``(T, E)`` or 3 ``(R, T, E)``
    """

    rollout: np.ndarray
    steps: np.ndarray
    env: np.ndarray
    mask: np.ndarray
    first_starts: np.ndarray
    ndim: int

    def take(self, data: np.ndarray, zero_padding: bool = False) -> np.ndarray:
        """The windows of ``data`` (laid out as ``episode_starts``, any trailing axes): ``(n, L, ...)``.

        Past a window's end the values are those of the clamped step, or 0 with ``zero_padding``.
        """
        data = np.asarray(data)
        if self.ndim == 1:
            out = data[self.steps]
        elif self.ndim == 2:
            out = data[self.steps, self.env[:, None]]
        else:
            out = data[self.rollout[:, None], self.steps, self.env[:, None]]
        if zero_padding:
            out[~self.mask] = 0
        return out

    def take_obs(self, obs: Observations, zero_padding: bool = False) -> Observations:
        """:meth:`take` of an observation array or of every array of a dict of them."""
        return map_obs(obs, lambda a: self.take(a, zero_padding))

    def first(self, data: np.ndarray) -> np.ndarray:
        """``data`` at each window's first step: ``(n, ...)``."""
        data = np.asarray(data)
        t0 = self.steps[:, 0]
        if self.ndim == 1:
            return data[t0]
        if self.ndim == 2:
            return data[t0, self.env]
        return data[self.rollout, t0, self.env]


def sample_windows(episode_starts: np.ndarray, n: int, length: int, rng: np.random.Generator) -> Windows:
    """``n`` random windows of at most ``length`` steps of data laid out as ``episode_starts`` (see the
    module docstring); ``episode_starts`` is truthy where an episode begins."""
    starts = np.asarray(episode_starts)
    if starts.ndim not in (1, 2, 3):
        raise ValueError(f"episode_starts must be (T,), (T, E) or (R, T, E), got shape {starts.shape}")
    grid = (
        starts.reshape((1,) * (3 - starts.ndim) + starts.shape) if starts.ndim > 1 else starts[None, :, None]
    )
    n_rollouts, n_steps, n_envs = grid.shape
    flat = rng.integers(0, n_rollouts * n_steps * n_envs, size=int(n))
    rollout, rest = flat // (n_steps * n_envs), flat % (n_steps * n_envs)
    t0, env = rest // n_envs, rest % n_envs
    steps = t0[:, None] + np.arange(int(length))[None, :]
    in_rollout = steps < n_steps
    steps = np.minimum(steps, n_steps - 1)
    inner = grid[rollout[:, None], steps, env[:, None]].astype(bool)
    first_starts = inner[:, 0].copy()
    inner[:, 0] = False
    mask = in_rollout & (np.cumsum(inner, axis=1) == 0)
    return Windows(rollout, steps, env, mask, first_starts, starts.ndim)
