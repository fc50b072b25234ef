# rl-zoo3 hyperparameters for TunnelFlight-v0, the same values as train.config.TrainConfig's
# defaults (python -m train), so both clients train the same PPO.
#
#   python -m rl_zoo3.train --algo ppo --env TunnelFlight-v0 --gym-packages tunnel_env \
#       --conf-file train/hyperparams/ppo.yml --env-kwargs task:"'bounding'" randomize:True
#
# With the CBF shield in the loop use ppo_shield.yml (same values plus env_wrapper).
TunnelFlight-v0:
  n_envs: 32
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 64
  batch_size: 512
  n_epochs: 10
  learning_rate: !!float 6e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64])"
