# RecurrentPPO (sb3_contrib.RecurrentPPO, rl-zoo3's `ppo_lstm`): the recurrent RL baseline, i.e. RIRL
# without the imitation reward. Store entries use sb3_rirl's fast-path LSTM policy (same weights and
# numbers as sb3-contrib's, faster training); basic settings shared with the other files (fair comparison).

RFIDStoreSmall-v0: &store
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'sb3_rirl.networks.policies.MlpLstmPolicy'
  normalize: false
  n_steps: 256
  batch_size: 512
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), lstm_hidden_size=128, enable_critic_lstm=True)"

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

# Copied from rl-zoo3 2.9.2's ppo_lstm.yml (tuned; its benchmark: CartPoleNoVel-v1 500 +/- 0,
# PendulumNoVel-v1 -217.9 +/- 140.1 at 1e5 steps).
PendulumNoVel-v1:
  normalize: true
  n_envs: 4
  n_timesteps: !!float 1e5
  policy: 'MlpLstmPolicy'
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: !!float 1e-3
  clip_range: 0.2
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs: "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"

CartPoleNoVel-v1:
  normalize: true
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpLstmPolicy'
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  ent_coef: 0.0
  learning_rate: lin_0.001
  clip_range: lin_0.2
  policy_kwargs: "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"

# highway-env racetrack, velocities hidden (sb3_rirl.envs.racetrack, docs/highway.md): store settings.
RacetrackNoVel-v0:
  <<: *store
