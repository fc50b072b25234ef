"""PPO training for TunnelFlight (stable-baselines3), with ``--shield none|train|deploy``.

    python -m train --task bounding --shield train --total-timesteps 300000 --run-dir runs/x
    from train import load_policy; policy = load_policy("train/policies/bounding_none")
"""

from train.config import SHIELD_MODES, TrainConfig
from train.policy import TrainedPolicy, load_policy
from train.run_dir import CheckpointError

__all__ = ["SHIELD_MODES", "CheckpointError", "TrainConfig", "TrainedPolicy", "load_policy"]
