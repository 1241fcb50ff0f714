"""CI-sized learning smoke: RIRL on RFIDStoreSmall-v0 reads more tags than its initial policy.

Small networks, 20k steps, demonstrations recorded by the registered scripted expert at the first
``learn()`` (``demonstrations=None``). About 15 s on one core. Learning quality itself is measured in
``benchmarks/``, not here.
"""

import numpy as np
import pytest

from sb3_rirl.envs import make_store_vec_env
from sb3_rirl.rirl import RIRL


def tags_read_fraction(model: RIRL, n_episodes: int = 8, seed: int = 100) -> float:
    """Mean fraction of tags read at the end of ``n_episodes`` stochastic episodes (one per sub-env)."""
    env = make_store_vec_env("RFIDStoreSmall-v0", n_envs=n_episodes, seed=seed)
    obs, state, starts = env.reset(), None, np.ones(n_episodes, dtype=bool)
    fraction = np.full(n_episodes, np.nan)
    while np.isnan(fraction).any():
        actions, state = model.predict(obs, state=state, episode_start=starts, deterministic=False)
        obs, _, starts, infos = env.step(actions)
        for i in np.flatnonzero(starts & np.isnan(fraction)):
            fraction[i] = infos[i]["tags_read"] / infos[i]["tags_total"]
    env.close()
    return float(fraction.mean())


@pytest.mark.slow
def test_rirl_improves_tags_read_on_the_small_store():
    env = make_store_vec_env("RFIDStoreSmall-v0", n_envs=8, seed=2)
    model = RIRL(
        "MlpLstmPolicy", env, n_demo_episodes=8, mu=0.5, reward_form="logit", normalize_imitation_reward=True,
        n_steps=64, batch_size=256, n_epochs=4, learning_rate=1e-3,
        policy_kwargs={"lstm_hidden_size": 32, "net_arch": [64]},
        # no gradient penalty: it slows the first 20k steps of this tiny config (tags read 0.28 -> 0.33 with
        # it, -> 0.73 without; docs/results.md); the test is that the loop learns at all
        discriminator_kwargs={"lstm_hidden_size": 32, "net_arch": [32], "window_length": 16, "batch_size": 16,
                              "gradient_penalty": 0.0},
        seed=2,
    )  # fmt: skip
    before = tags_read_fraction(model)
    model.learn(20_000)
    assert model.expert_demonstrations is not None and model.expert_demonstrations.n_episodes == 8
    after = tags_read_fraction(model)
    assert after > before + 0.1, (before, after)
