# As ppo.yml, with the CBF shield (tunnel_env.shield.CBFShield, default barrier preset)
# wrapped around every training env (the --shield train mode of python -m train).
#
#   python -m rl_zoo3.train --algo ppo --env TunnelFlight-v0 --gym-packages tunnel_env \
#       --conf-file train/hyperparams/ppo_shield.yml --env-kwargs task:"'proximity'" randomize:True
TunnelFlight-v0:
  env_wrapper:
    - tunnel_env.shield.CBFShield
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
