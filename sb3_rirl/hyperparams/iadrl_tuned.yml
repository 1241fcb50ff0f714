# IADRL (sb3_rirl.iadrl.IADRL) with rirl_tuned.yml's adversarial and BC keys: the memoryless twin of
# rirl_tuned, as iadrl.yml is the twin of rirl.yml, so `rirl compare --algos rirl_tuned iadrl_tuned` changes
# only the LSTMs (the measured pair, on the paper's store: docs/results.md).
# Everything but the adversarial and BC keys is iadrl.yml's, and those keys are rirl_tuned.yml's but for
# the discriminator's LSTM (checked by tests/test_zoo.py).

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
  # tuned: rirl_tuned.yml's mu, reward form and BC loss instead of the paper's 0.1 r_env + 0.9 log D
  mu: 0.5
  reward_form: logit
  normalize_imitation_reward: true
  bc_coef: 3.0
  bc_n_updates: 16
  discriminator_kwargs: &disc {net_arch: [128, 128]}
  demonstrations: {expert: scripted, episodes: 50}

RFIDStoreMedium-v0: &medium
  <<: *store
  n_timesteps: !!float 3e6
  # rl-zoo3's linear schedule, 3e-4 falling to 0 at the budget (docs/results.md, "A decaying learning rate")
  learning_rate: lin_3e-4

RFIDStoreMediumCoverage-v0:
  <<: *medium
  # the coverage sensor is the policy's alone: D sees the paper's 169 features, not the trail (the
  # expert's short episodes give it away otherwise; docs/results.md, "A coverage sensor")
  discriminator_kwargs: {net_arch: [128, 128], observation_slice: [0, 169]}

RFIDStoreDynamic-v0:
  <<: *store
  n_timesteps: !!float 3e6

RFIDStore-v0:
  <<: *store
  n_timesteps: !!float 1e7

# NoVel ids: ppo.yml's entries plus the adversarial keys; demonstrations from the twin expert
# (see rirl.yml).
CartPoleNoVel-v1:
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
  mu: 0.5
  # -log(1 - D) >= 0: CartPole terminates on failure, and log D <= 0 per step rewards falling early
  # (measured: GAIL with log D returned 9.3-10.2 of 500, docs/results.md, GAIL side by side)
  reward_form: neg_log_1m_d
  discriminator_kwargs: *disc
  demonstrations: &novel-demos {expert: scripted, episodes: 20}

PendulumNoVel-v1:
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
  mu: 0.5
  reward_form: log_d
  discriminator_kwargs: *disc
  demonstrations: *novel-demos

# highway-env racetrack, velocities hidden (sb3_rirl.envs.racetrack, docs/highway.md): store settings,
# demonstrations from the registered racetrack expert (1,500-step episodes).
RacetrackNoVel-v0:
  <<: *store
  demonstrations: {expert: scripted, episodes: 20}
  # -log(1 - D) >= 0, not the paper's log D <= 0: the racetrack terminates on failure, and a negative
  # per-step reward taught every learner to leave the road at step 2 (docs/highway.md, Comparison)
  reward_form: neg_log_1m_d
