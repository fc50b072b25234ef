# rl-zoo3 hyperparameters for TunnelFlight-v1: TrainConfig's defaults (tunnelflight-train),
# written by python -m tunnelflight.train.zoo --write; do not edit by hand.
#
#   python -m rl_zoo3.train --algo ppo --env TunnelFlight-v1 --gym-packages tunnel_env \
#       --conf-file $(tunnelflight-train --print-hyperparams ppo) --env-kwargs task:"'bounding'" randomize:True
#
# With the CBF shield in the loop use ppo_shield.yml (the same values plus env_wrapper).
TunnelFlight-v1:
  n_envs: 32
  n_timesteps: 200000
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 64
  batch_size: 512
  n_epochs: 10
  learning_rate: !!float 0.0006
  gamma: !!float 0.99
  gae_lambda: !!float 0.95
  clip_range: !!float 0.2
  ent_coef: !!float 0
  policy_kwargs: 'dict(net_arch=[64, 64])'
