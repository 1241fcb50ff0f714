!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
  - - clip_range
    - lin_0.2
  - - demonstrations
    - episodes: 20
      expert: scripted
  - - discriminator_kwargs
    - lstm_hidden_size: 128
      net_arch:
      - 128
      - 128
  - - ent_coef
    - 0.0
  - - gae_lambda
    - 0.8
  - - gamma
    - 0.98
  - - learning_rate
    - lin_0.001
  - - mu
    - 0.5
  - - n_envs
    - 8
  - - n_epochs
    - 20
  - - n_steps
    - 32
  - - n_timesteps
    - 100000.0
  - - normalize
    - true
  - - policy
    - MlpLstmPolicy
  - - policy_kwargs
    - dict( ortho_init=False, activation_fn=nn.ReLU, lstm_hidden_size=64, enable_critic_lstm=True,
      net_arch=dict(pi=[64], vf=[64]) )
  - - reward_form
    - neg_log_1m_d
