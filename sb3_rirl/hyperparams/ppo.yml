# PPO (stable_baselines3.PPO): the memoryless RL baseline.
# rl-zoo3 format; used by `python -m sb3_rirl.train --algo ppo`, `rirl train` and `rirl compare`.
#
# Fair comparison: every store entry shares its basic settings (n_envs, n_steps, batch_size, n_epochs,
# learning_rate, gamma, gae_lambda, ent_coef, network sizes, budget) with gail.yml, iadrl.yml,
# ppo_lstm.yml and rirl.yml; tests/test_zoo.py checks that they agree.

# Store presets: feasibility-study settings (n_steps 256 x 8 envs, batch 512, 5 epochs, lr 3e-4,
# gamma 0.99, lambda 0.95, no entropy bonus, pi/vf [256, 256]).
RFIDStoreSmall-v0: &store
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: false
  n_steps: 256
  batch_size: 512
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]))"

RFIDStoreMedium-v0: &medium
  <<: *store
  n_timesteps: !!float 3e6
  # rl-zoo3's linear schedule, 3e-4 falling to 0 at the budget (docs/results.md, "A decaying learning rate")
  learning_rate: lin_3e-4

RFIDStoreMediumCoverage-v0:
  <<: *medium

RFIDStoreDynamic-v0:
  <<: *store
  n_timesteps: !!float 3e6

RFIDStore-v0:
  <<: *store
  n_timesteps: !!float 1e7

# NoVel ids (rl-zoo3): rl-zoo3's CartPole-v1 / Pendulum-v1 PPO entries plus the observation
# normalisation of its ppo_lstm NoVel entries, so that they match ppo_lstm.yml / rirl.yml.
CartPoleNoVel-v1: &cartpole
  normalize: true
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_0.001
  clip_range: lin_0.2
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[64], vf=[64]))"

PendulumNoVel-v1: &pendulum
  normalize: true
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  clip_range: 0.2
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, net_arch=dict(pi=[64], vf=[64]))"

# The fully observed twins (rl-zoo3's tuned ppo.yml entries): experts for the NoVel demonstrations.
CartPole-v1:
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_0.001
  clip_range: lin_0.2

Pendulum-v1:
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  clip_range: 0.2
  use_sde: true
  sde_sample_freq: 4

# highway-env racetrack, velocities hidden (sb3_rirl.envs.racetrack, docs/highway.md): store settings.
RacetrackNoVel-v0:
  <<: *store
