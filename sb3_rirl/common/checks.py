"""Fail early and clearly on non-finite values: a ``VecEnv`` wrapper and a parameter check before saving."""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecCheckNan, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

__all__ = ["VecCheckFinite", "check_finite_parameters"]


class VecCheckFinite(VecCheckNan):
    """SB3's ``VecCheckNan`` (raising), naming the env index and the step count of each non-finite value.

    A NaN observation would otherwise crash deep inside torch's ``Normal`` ("found invalid values: nan")
    and a NaN reward would silently turn the policy's weights NaN one update later.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv, raise_exception=True, warn_once=False, check_inf=True)
        self.n_steps = 0

    def step_wait(self) -> VecEnvStepReturn:
        self.n_steps += 1
        return super().step_wait()

    def check_array_value(self, name: str, value: np.ndarray) -> list[tuple[str, str]]:
        value = np.asarray(value, dtype=float) if value.dtype == object else value
        if not np.issubdtype(value.dtype, np.floating):
            return []
        found = []
        for kind, bad in (("inf", np.isinf(value)), ("nan", np.isnan(value))):
            if bad.any():
                envs = sorted({int(i) for i in np.argwhere(bad)[:, 0]}) if value.ndim else []
                where = f"{name} of env index(es) {envs} at step {self.n_steps}" if envs else name
                found.append((where, kind))
        return found


def check_finite_parameters(model: BaseAlgorithm) -> None:
    """Raise ``ValueError`` naming the first non-finite parameter of ``model``'s policy (and discriminator)."""
    modules: dict[str, th.nn.Module] = {"policy": model.policy}
    discriminator = getattr(model, "discriminator", None)
    if isinstance(discriminator, th.nn.Module):
        modules["discriminator"] = discriminator
    for owner, module in modules.items():
        for name, param in module.named_parameters():
            if not th.isfinite(param).all():
                raise ValueError(
                    f"{owner} parameter {name!r} is not finite (NaN/inf): the model is not saved, so an earlier "
                    "good file is kept. Check the env's rewards and observations and the learning rate."
                )
