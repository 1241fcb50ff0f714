"""benchmarks/flops.py: its counts equal the arithmetic of the networks, LSTMs included, split into parts."""

from __future__ import annotations

import pytest
import rl_zoo3.import_envs  # noqa: F401  (registers CartPoleNoVel-v1)
from adversarial_fixtures import TINY_RECURRENT_D, cartpole_demos, cartpole_env
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from sb3_rirl.recurrent_ppo import RecurrentPPO

N_STEPS, N_ENVS, OBS, ACTIONS, HIDDEN = (
    16,
    2,
    4,
    2,
    8,
)  # CartPoleNoVel-v1: 4 observations (2 zeroed), 2 actions


@pytest.fixture
def flops(benchmark_module):
    return benchmark_module("flops")


def linear(n_in: int, n_out: int) -> int:
    """FLOPs of one linear layer on one sample (a multiply and an add per weight)."""
    return 2 * n_in * n_out


def lstm(n_in: int, hidden: int) -> int:
    """FLOPs of one LSTM step on one sample: the four gates' input and recurrent products."""
    return linear(n_in, 4 * hidden) + linear(hidden, 4 * hidden)


def tiny(algo, policy, env=None, **kwargs):
    """``algo`` with one short rollout and one epoch on CartPoleNoVel-v1."""
    env = make_vec_env("CartPoleNoVel-v1", n_envs=N_ENVS, seed=0) if env is None else env
    return algo(policy, env, n_steps=N_STEPS, batch_size=16, n_epochs=1, seed=0, **kwargs)


def recurrent_heads() -> tuple[int, int]:
    """Per-step FLOPs of the actor and of the critic of an LSTM policy without hidden layers; the critic has
    its own LSTM (enable_critic_lstm)."""
    return lstm(OBS, HIDDEN) + linear(HIDDEN, ACTIONS), lstm(OBS, HIDDEN) + linear(HIDDEN, 1)


def test_rollout_of_an_mlp_policy_is_its_forward_pass(flops):
    model = tiny(PPO, "MlpPolicy", policy_kwargs=dict(net_arch=[HIDDEN]))
    counted = flops.count_rollout(model)
    actor = linear(OBS, HIDDEN) + linear(HIDDEN, ACTIONS)
    critic = linear(OBS, HIDDEN) + linear(HIDDEN, 1)
    # every step runs both heads; the last values (the critic on each env) once per rollout
    assert counted["rollout"] == pytest.approx(actor + critic + critic / N_STEPS)
    assert counted["discriminator"] == 0
    assert counted["train"] > 0
    assert counted["total"] == pytest.approx(counted["rollout"] + counted["train"])


def test_lstms_are_counted(flops):
    """With oneDNN on, the fused LSTM kernel is invisible to the counter: the count switches it off."""
    model = tiny(RecurrentPPO, "MlpLstmPolicy", policy_kwargs=dict(net_arch=[], lstm_hidden_size=HIDDEN))
    counted = flops.count_rollout(model)
    actor, critic = recurrent_heads()
    assert counted["rollout"] == pytest.approx(actor + critic + critic / N_STEPS)


def test_the_discriminator_is_its_own_part(flops):
    from sb3_rirl import RIRL

    model = tiny(
        RIRL,
        "MlpLstmPolicy",
        cartpole_env(N_ENVS),
        demonstrations=cartpole_demos(),
        policy_kwargs=dict(net_arch=[], lstm_hidden_size=HIDDEN),
        discriminator_kwargs=TINY_RECURRENT_D,
    )
    model.learn(N_STEPS * N_ENVS)  # D's optimiser state and context exist before the count, as in the script
    counted = flops.count_rollout(model)
    assert counted["discriminator"] > 0
    assert counted["total"] == pytest.approx(counted["rollout"] + counted["discriminator"] + counted["train"])
    actor, critic = recurrent_heads()
    # RIRL recomputes the last values after relabelling: the critic once more per env and rollout
    assert counted["rollout"] == pytest.approx(actor + critic + 2 * critic / N_STEPS)
    assert "train" not in model.__dict__ and "train_discriminator" not in model.__dict__  # wrappers gone
