# RIRL (sb3_rirl.rirl.RIRL): RecurrentPPO + an LSTM GAIL discriminator, reward mu*r_env + (1-mu)*r_im.
# rl-zoo3 format plus the adversarial keys, all plain YAML:
#   mu                    weight of the environment reward (paper: 0.1)
#   reward_form           imitation reward from D: log_d | neg_log_1m_d | logit
#   discriminator_kwargs  mapping passed to the discriminator (not eval'd, unlike policy_kwargs)
#   discriminator_class   lstm (RIRL's default) | mlp (IADRL's and GAIL's): the kind of D
#   demonstrations        a path to a saved Demonstrations file, or {expert: scripted, episodes: N[, noise: S]}:
#                         recorded from the expert registered for the env id (sb3_rirl.experts) at the
#                         first learn(). sb3_rirl.experiments.zoo translates the mapping into
#                         demonstrations=None, n_demo_episodes=N before the model is built.
# Basic settings are those of ppo_lstm.yml (fair comparison; checked by tests/test_zoo.py).

RFIDStoreSmall-v0: &store
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpLstmPolicy'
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
  # paper-faithful adversarial settings (section III: mu = 0.1, D = LSTM 128 + two 128-unit layers)
  mu: 0.1
  reward_form: log_d
  discriminator_kwargs: &disc {net_arch: [128, 128], lstm_hidden_size: 128}
  demonstrations: &store-demos {expert: scripted, episodes: 50}

RFIDStoreMedium-v0: &medium
  <<: *store
  n_timesteps: !!float 3e6
  # rl-zoo3's linear schedule, 3e-4 falling to 0 at the budget (docs/results.md, "A decaying learning rate")
  learning_rate: lin_3e-4

RFIDStoreMediumCoverage-v0:
  <<: *medium
  # the coverage sensor is the policy's alone: D sees the paper's 169 features, not the trail (the
  # expert's short episodes give it away otherwise; docs/results.md, "A coverage sensor")
  discriminator_kwargs: {net_arch: [128, 128], lstm_hidden_size: 128, observation_slice: [0, 169]}

RFIDStoreDynamic-v0:
  <<: *store
  n_timesteps: !!float 3e6

RFIDStore-v0:
  <<: *store
  n_timesteps: !!float 1e7

# NoVel ids: rl-zoo3's tuned ppo_lstm entries plus the adversarial keys. Demonstrations come from an
# SB3 PPO expert trained on the fully observed twin (CartPole-v1 / Pendulum-v1) that acts from the
# unmasked state while the recorded observations keep the velocity mask; sb3_rirl.experiments.zoo registers it as
# the expert of the NoVel id (trained once with rl-zoo3's ppo.yml settings, then cached).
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
  policy_kwargs: &novel-policy "dict(
                    ortho_init=False,
                    activation_fn=nn.ReLU,
                    lstm_hidden_size=64,
                    enable_critic_lstm=True,
                    net_arch=dict(pi=[64], vf=[64])
                  )"
  mu: 0.5
  reward_form: log_d
  discriminator_kwargs: *disc
  demonstrations: &novel-demos {expert: scripted, episodes: 20}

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
  policy_kwargs: *novel-policy
  mu: 0.5
  # -log(1 - D) >= 0: CartPole terminates on failure, and log D <= 0 per step rewards falling early
  # (measured: GAIL with log D returned 9.3-10.2 of 500, docs/results.md, GAIL side by side)
  reward_form: neg_log_1m_d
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
