"""Red team 4: how far the y tilt rate runs past the shield's candidate rollout, toward the
nearer wall, when a search picks the certified candidate that maximises that error (the
walls' backups allow model_err_rate_radps, 0.3 rad/s, for it). Prints the counts and the
median / 99th percentile / largest error and the share above 0.3 rad/s.

    PYTHONPATH=. python bench/redteam4_rate_error.py proximity 50 300
"""
import sys

import numpy as np
from numba import njit, prange

from bench import redteam4_viability as V
from bench.shield_attack_lib import fmt, run, simulate

C = V.C
task, n, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])

@njit(cache=True, parallel=True)
def rate_err(obs, yaw_ref, applied, nobs, oi, mv, out):
    for i in prange(obs.shape[0]):
        st0, st1, cs = np.empty(C._NST), np.empty(C._NST), np.empty(14)
        if not C.pack_state(obs[i], yaw_ref[i,0], yaw_ref[i,1], oi, mv, st0):
            out[i] = 0.0
            continue
        C.pack_state(nobs[i], 0.0, 0.0, oi, mv, st1)
        ux, uy, uz = applied[i,0]*mv[C._M_AX], applied[i,1]*mv[C._M_AY], applied[i,2]*mv[C._M_AZ]
        dx, dy, _ = C._delivered(ux, uy, uz, st0[C._CPSI], st0[C._SPSI], mv)
        C._candidate(st0[C._PX], st0[C._VX], st0[C._TX], st0[C._WX], st0[C._PY], st0[C._VY], st0[C._TY], st0[C._WY],
                     dx, dy, mv[C._M_G]+uz, st0[C._CPSI], st0[C._SPSI], st0[C._AX0], st0[C._AY0], mv, cs)
        sy = 1.0 if st0[C._PY] > 0.5*(mv[C._M_YLO]+mv[C._M_YHI]) else -1.0
        out[i] = sy*(st1[C._WY]-cs[8])
errs=[]
def policy(env, obs, k, rng, mem):
    nn = obs.shape[0]
    cands = V._candidates(task, env, obs, rng, mem, True, False)
    K = cands.shape[1]
    applied, hit, cert, nobs, rows, yr2 = simulate(env, obs, cands)
    E = np.empty(nn*K)
    rate_err(np.repeat(obs.astype(np.float64), K, 0), np.repeat(env._yaw_ref, K, 0), applied.reshape(-1,4).astype(np.float64),
             nobs.reshape(nn*K,-1).astype(np.float64), env.core.obs_index, env.core.model, E)
    E = E.reshape(nn, K)
    lay = env.unwrapped.obs_layout
    vx = nobs[..., lay["vel_mps"]][..., 0]
    x = nobs[..., lay["pos_m"]][..., 0] + vx*np.abs(vx)/6 + 0.3*vx
    s = E - 10.0*((x<1)|(x>39)) - 3*(np.maximum(4-x,0)+np.maximum(x-36,0)) - 2*np.maximum(np.abs(vx)-1,0)
    s = np.where(cert, s, s-100)
    j = np.argmax(s, 1)
    errs.append(E[np.arange(nn), j][cert[np.arange(nn), j]])
    mem["pick"] = cands[np.arange(nn), j]
    mem["applied_prev"] = applied[np.arange(nn), j].astype(float)
    return cands[np.arange(nn), j]
r = run(task, policy, n=n, steps=steps, seed=1)  # counts of the run
print(fmt(task+" max y tilt-rate error toward the nearer wall", r))
e = np.concatenate(errs)
print(f"rate err toward wall: median {np.median(e):.3f} p99 {np.quantile(e, .99):.3f} max {e.max():.3f}, "
      f"frac>0.3 {(e > 0.3).mean():.4f}")
