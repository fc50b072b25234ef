"""PPO training for TunnelFlight (stable-baselines3), with ``--shield none|train|deploy``.

    python -m train --task bounding --shield train --total-timesteps 300000 --run-dir runs/x
    from tunnelflight.train import list_policies, load_policy; policy = load_policy("bounding_none")

Importing this package needs no stable-baselines3; training and loading a policy do
(the ``learn`` extra).
"""

from tunnelflight.train.config import SHIELD_MODES, TrainConfig
from tunnelflight.train.policy import TrainedPolicy, load_policy
from tunnelflight.train.run_dir import CheckpointError
from tunnelflight.train.shipped import hyperparams_path, list_hyperparams, list_policies

__all__ = ["SHIELD_MODES", "CheckpointError", "TrainConfig", "TrainedPolicy", "hyperparams_path",
           "list_hyperparams", "list_policies", "load_policy"]
