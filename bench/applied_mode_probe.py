"""Why a PPO run diverges: resume a run from one of its checkpoints for a few updates and
print, for the rollout it collects, each stored action's distance from the rollout
policy's mean in standard deviations (z), the stored log-probabilities, and the
log-ratio pi_new / pi_old per epoch of the update (docs/training.md, "Learning from the
applied action").

    PYTHONPATH=. python bench/applied_mode_probe.py RUN_DIR/seed_0 STEP [N_UPDATES] [--unbounded]

STEP: a checkpoint step of that run (its checkpoints/step_<STEP> directory).
"""

import argparse
from pathlib import Path

import numpy as np
import torch as th

from tunnelflight.train import run_dir as rd
from tunnelflight.train.config import TrainConfig
from tunnelflight.train.envs import make_vec_env
from tunnelflight.train.policy import load_model_files
from tunnelflight.train.trainer import algo_class

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("run", type=Path, help="one seed's run directory")
ap.add_argument("step", type=int, help="checkpoint step")
ap.add_argument("n_updates", type=int, nargs="?", default=1)
ap.add_argument("--unbounded", action="store_true",
                help="store every applied action, however far in the tail (no MAX_SIGMAS bound)")
args = ap.parse_args()
if args.unbounded:
    from tunnelflight.train import applied_action

    applied_action.replace_applied.__defaults__ = (float("inf"),)
run, step, n_updates = args.run, args.step, args.n_updates
cfg = TrainConfig.from_dict(rd.read_json(run / "config.json", "cfg"))
th.set_num_threads(1)
ck = run / "checkpoints" / f"step_{step:010d}"
base = algo_class(cfg)

class Probe(base):
    def train(self):
        buf = self.rollout_buffer
        obs = th.as_tensor(buf.observations.reshape(-1, buf.observations.shape[-1]))
        acts = th.as_tensor(buf.actions.reshape(-1, buf.actions.shape[-1]))
        with th.no_grad():
            dist = self.policy.get_distribution(obs).distribution
            mu, sd = dist.mean, dist.stddev
        z = ((acts - mu) / sd).numpy()
        # the shield's applied actions lie inside the box; PPO's own samples need not
        inbox = (np.abs(acts.numpy()) <= 1.0).all(1)
        face = (np.abs(acts.numpy()) == 1.0).any(1)
        maxz = np.abs(z).max(1)
        lp = buf.log_probs.ravel()
        print(f"  std per dim {sd[0].numpy().round(3)}  mean|mu| {mu.abs().mean(0).numpy().round(2)}")
        print(f"  rows in box {inbox.mean():.3f}, any dim on face {face.mean():.3f}")
        print(f"  max|z| per row: pctl 50/90/99/max = {np.percentile(maxz,[50,90,99]).round(2)} {maxz.max():.1f}")
        print(f"  stored log_prob pctl 1/50/max = {np.percentile(lp,[1,50]).round(1)} {lp.max():.1f}; min {lp.min():.1f}")
        olds, news = [], []
        get0 = buf.get
        def get(bs):
            for b in get0(bs):
                olds.append(b.old_log_prob.detach().clone())
                yield b
        buf.get = get
        ev0 = self.policy.evaluate_actions
        def ev(o, a):
            values, log_prob, entropy = ev0(o, a)
            news.append(log_prob.detach().clone())
            return values, log_prob, entropy
        self.policy.evaluate_actions = ev
        super().train()
        del self.policy.evaluate_actions
        buf.get = get0
        per_batch = len(olds) // self.n_epochs if self.n_epochs else len(olds)
        for ep in range(len(olds) // per_batch):
            lr = th.cat([n - o for n, o in zip(news[ep*per_batch:(ep+1)*per_batch], olds[ep*per_batch:(ep+1)*per_batch], strict=True)]).numpy()
            print(f"   epoch {ep}: log-ratio min/1%/99%/max {lr.min():.2g} {np.percentile(lr,1):.2g} {np.percentile(lr,99):.2g} {lr.max():.3g}; |lr|>log(1.2): {(np.abs(lr)>np.log(1.2)).mean():.2f}")
        with th.no_grad():
            _, lpn, _ = self.policy.evaluate_actions(obs, acts)
        lr = (lpn.numpy() - lp)
        big = np.argsort(-lr)[:3]
        print(f"  after update: log-ratio max {lr.max():.3g}, rows >10: {(lr>10).sum()}, their max|z| at rollout {maxz[big].round(1)} face {face[big]}")
        print(f"  logger kl {self.logger.name_to_value.get('train/approx_kl')} clip {self.logger.name_to_value.get('train/clip_fraction')}")

venv = make_vec_env(cfg, training=True, seed=cfg.seed + step)
model, vecnorm, _ = load_model_files(ck, algo_class=Probe)
vecnorm.set_venv(venv)
model.set_env(vecnorm)
model.set_random_seed(cfg.seed + step)
print("checkpoint", ck)
model.learn(n_updates * cfg.n_steps * cfg.n_envs, reset_num_timesteps=False)
