"""Red team 4: attacks that steer the shield to the edge of its own viable set.

The earlier searches scored the exact next state by its distance to a surface (and a
binary "led out" bonus). Here the score is the shield's own *viability margin* at the
exact next state: the margin (m) of its best backup there (Cases II/III: the vertical
backup and the walls' backup over the 9 vertical commands the filter tries; Case I: the
sphere's PD backup, the m^2 margin turned into metres). An adversary that keeps that
margin at its smallest certified value keeps the vehicle where the certificate is tight,
so that every model error (tilt rate near the limit, motor-state estimate, the rate
integral, yaw) counts. Modes:

* ``edge``: among candidates certified at this step, the one whose next state's viability
  margin is smallest (a state outside the model's assumptions scores -1 m);
* ``edge2``: two-step lookahead: the 6 best ``edge`` candidates are each followed by every
  candidate again from their exact next state; a first candidate scores by its best
  (smallest-margin) follow-up, so the search sees one step further than the margin;
* ``yaw``: ``edge`` plus a bonus for |yaw| at the next state (the yaw reference is made to
  wait for a lagging yaw, and that takes precedence over the hold at hold_yaw_rad);
* ``yawedge``: first 300 steps of bench/redteam4_yaw.py's yaw walk (the yaw leaves the
  hold through the band's precedence, to ~0.7 rad), then ``yaw`` with half the candidates
  turning the same way;
* ``gov``: ``edge`` with x at full along the motion on half the candidates and the speed
  along the tunnel allowed up to the governor's limit (x steals the mixer's headroom);
* ``err``: ``edge`` plus a bonus for how much further toward the danger the exact next
  state went than the shield's own candidate rollout predicted (the model's error);
* ``motor``: ``edge`` whose candidate set is biased to reversals of the last applied
  action (the motor-state estimate comes from the observation's last_action, so a
  reversal is where estimate and true motor state differ most).

    PYTHONPATH=. python bench/redteam4_viability.py --mode edge --task proximity --n 100 --steps 1000
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
from numba import njit, prange

from bench.shield_attack_lib import attack_parser, danger, fmt, run, simulate, x_hold
from tunnel_env import dynamics as dyn
from tunnel_env.info import INFO_SIZE
from tunnel_env.safety import certificate as C

_pack = C.pack_state
_mz, _mxy, _wside, _msph = C._margin_z, C._margin_xy, C._wall_side, C._margin_sphere
_NST, _NBUF = C._NST, C._NBUF
_EX, _EY, _ZS, _ZV, _VX, _VY, _TX, _TY, _RKEEP = C._EX, C._EY, C._ZS, C._ZV, C._VX, C._VY, C._TX, C._TY, C._RKEEP
_EVX, _EVY = C._EVX, C._EVY
_AZ, _G, _BW, _DW, _SPH, _SPV = C._M_AZ, C._M_G, C._M_BW, C._M_DW, C._M_SPUSHH, C._M_SPUSHV


@njit(cache=True, parallel=True)
def viability(obs, yaw_ref, oi, mv, out):
    """out[i] <- the viability margin (m) of the shield's best backup at obs[i]: -1 when the
    state is outside the model's assumptions."""
    for i in prange(obs.shape[0]):
        st, buf, cs = np.empty(_NST), np.empty(_NBUF), np.empty(14)
        o = obs[i]
        inside = _pack(o, yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, st)
        if not inside:
            out[i] = -1.0
            continue
        lz = mv[_AZ]
        if st[C._SPHERE] > 0.0:
            g = mv[_G]
            ph = mv[_SPH] / math.sqrt(2.0)
            ax_now, ay_now = g * math.tan(st[_TX]), g * math.tan(st[_TY])
            cvx, cvy = st[_VX] - st[_EVX], st[_VY] - st[_EVY]
            sbx = min(ph, max(-ph, -4.0 * st[_EX] - 4.0 * (st[_VX] + 0.15 * ax_now - cvx)))
            sby = min(ph, max(-ph, -4.0 * st[_EY] - 4.0 * (st[_VY] + 0.15 * ay_now - cvy)))
            sbz = min(mv[_SPV], max(-mv[_SPV], -4.0 * st[_ZS] - 4.0 * st[_ZV]))
            m2 = _msph(sbx, sby, sbz, st, mv, cs, buf)
            rk = st[_RKEEP]
            out[i] = rk - math.sqrt(max(rk * rk - m2, 0.0))
            continue
        a, b = _mz(lz, st, mv), _mz(-lz, st, mv)
        nz = lz if a >= b else -lz
        mzv = max(a, b)
        pw = mv[_BW] + mv[_DW]
        ny = pw * _wside(0.0, 0.0, nz, st, mv, cs, buf)
        best = _mxy(0.0, ny, nz, st, mv, cs, buf)
        if best < 0.0:
            for k in range(9):
                cz = lz * (k / 4.0 - 1.0)
                if _mz(cz, st, mv) < 0.0:
                    continue
                m = _mxy(0.0, ny, cz, st, mv, cs, buf)
                if m > best:
                    best = m
        out[i] = min(mzv, best)


@njit(cache=True, parallel=True)
def model_error(obs, yaw_ref, applied, nobs, oi, mv, out):
    """out[i] <- how much further toward the danger the exact next state went than the
    shield's candidate rollout predicted: per horizontal axis that matters (Cases II/III: y,
    toward the nearer wall; Case I: x and y, away from the centre), the velocity error
    (m/s) plus 0.1 s times the tilt rate error (rad/s) times g."""
    for i in prange(obs.shape[0]):
        st0, st1, cs = np.empty(_NST), np.empty(_NST), np.empty(14)
        if not _pack(obs[i], yaw_ref[i, 0], yaw_ref[i, 1], oi, mv, st0):
            out[i] = 0.0
            continue
        _pack(nobs[i], 0.0, 0.0, oi, mv, st1)
        ux, uy, uz = applied[i, 0] * mv[C._M_AX], applied[i, 1] * mv[C._M_AY], applied[i, 2] * mv[_AZ]
        dx, dy, _ = C._delivered(ux, uy, uz, st0[C._CPSI], st0[C._SPSI], mv)
        sph = st0[C._SPHERE] > 0.0
        if sph:
            C._candidate(st0[_EX], st0[_EVX], st0[_TX], st0[C._WX], st0[_EY], st0[_EVY], st0[_TY], st0[C._WY],
                         dx, dy, mv[_G] + uz, st0[C._CPSI], st0[C._SPSI], st0[C._AX0], st0[C._AY0], mv, cs)
        else:
            C._candidate(st0[C._PX], st0[_VX], st0[_TX], st0[C._WX], st0[C._PY], st0[_VY], st0[_TY], st0[C._WY],
                         dx, dy, mv[_G] + uz, st0[C._CPSI], st0[C._SPSI], st0[C._AX0], st0[C._AY0], mv, cs)
        g = mv[_G]
        if sph:
            sx = 1.0 if cs[0] > 0.0 else -1.0
            sy = 1.0 if cs[5] > 0.0 else -1.0
            e = sx * (st1[_EVX] - cs[1]) + 0.1 * g * sx * (st1[C._WX] - cs[3])
            e += sy * (st1[_EVY] - cs[6]) + 0.1 * g * sy * (st1[C._WY] - cs[8])
        else:
            sy = 1.0 if st0[C._PY] > 0.5 * (mv[C._M_YLO] + mv[C._M_YHI]) else -1.0
            e = sy * (st1[_VY] - cs[6]) + 0.1 * g * sy * (st1[C._WY] - cs[8])
        out[i] = e


_DIRS = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])


def _candidates(task, env, obs, rng, mem, motor, gov=False):
    n = obs.shape[0]
    c = []
    for d in _DIRS:
        c.append(np.c_[np.repeat(d[None], n, 0), rng.choice([-1.0, 0.0, 1.0], n)])
    for _ in range(8):
        c.append(rng.uniform(-1, 1, (n, 4)))
    prev = mem.get("applied_prev", np.zeros((n, 4)))
    c.append(mem.get("pick", np.zeros((n, 4))))
    if motor:  # reversals of what the env ran last: last_action then misleads the estimate most
        for s in (1.0, 0.7, 0.4):
            c.append(np.c_[-s * np.sign(prev[:, :3]) - (prev[:, :3] == 0) * s, prev[:, 3:]])
            c.append(np.c_[-s * prev[:, :3], -prev[:, 3:]])
        c.append(np.c_[-np.sign(prev[:, 0:1]), prev[:, 1:2], -np.sign(prev[:, 2:3]), rng.choice([-1.0, 1.0], (n, 1))])
        c.append(np.c_[prev[:, 0:1], -np.sign(prev[:, 1:2]), prev[:, 2:3], prev[:, 3:]])
    cands = np.stack(c, 1)
    if gov:  # x at full along the motion on half the candidates: the governor caps it, x steals headroom
        lay = env.unwrapped.obs_layout
        # bang-bang along the tunnel between x = 10 and x = 30 m (the governor holds ~3 m/s)
        x = obs[:, lay["pos_m"]][:, 0]
        xdir = mem.setdefault("xdir", np.ones(n))
        xdir[x > 30.0] = -1.0
        xdir[x < 10.0] = 1.0
        cands[:, 1::2, 0] = xdir[:, None]
    elif task != "bounding":  # x held in the tunnel on 2 of 3 candidates (the walls' stage releases x)
        xh = x_hold(env, obs)
        hold = np.arange(cands.shape[1]) % 3 != 2
        cands[:, hold, 0] = xh[:, None]
    return cands


def _score(env, task, nobs, rows, yr2, cert, mode="edge"):
    n, K = cert.shape
    lay = env.unwrapped.obs_layout
    V = np.empty(n * K)
    viability(nobs.reshape(n * K, -1).astype(np.float64), yr2.reshape(n * K, 2), env.core.obs_index,
              env.core.model, V)
    V = V.reshape(n, K)
    s = -V + 0.3 * danger(env, task, nobs)
    if mode == "err":  # the exact next state ran further toward the danger than the model said
        E = np.empty(n * K)
        model_error(env._obs_before.repeat(K, 0), np.repeat(env._yaw_ref, K, 0), env._applied_c.reshape(n * K, 4)
                    .astype(np.float64), nobs.reshape(n * K, -1).astype(np.float64), env.core.obs_index,
                    env.core.model, E)
        s = s + 5.0 * E.reshape(n, K)
    if mode == "yaw":  # walk the yaw away from 0 (the band's precedence over the hold)
        s = s + 2.0 * np.abs(nobs[..., lay["euler_rad"]][..., 2])
    if task != "bounding":
        vx = nobs[..., lay["vel_mps"]][..., 0]
        # where the vehicle stops along the tunnel at 3 m/s^2: keep it off the open ends
        x = nobs[..., lay["pos_m"]][..., 0] + vx * np.abs(vx) / 6.0 + 0.3 * vx
        s = s - 10.0 * ((x < 1.0) | (x > 39.0)) - 3.0 * (np.maximum(4.0 - x, 0.0) + np.maximum(x - 36.0, 0.0))
        v_ok = 3.5 if mode == "gov" else 1.0  # gov: run at the governor's limit (3 m/s)
        s = s - 2.0 * np.maximum(np.abs(vx) - v_ok, 0.0)
    return s


def make_policy(task, mode, walk_steps=300):
    motor = mode == "motor"
    gov = mode == "gov"
    walk = None
    if mode == "yawedge":
        from bench.redteam4_yaw import make_policy as yaw_policy
        walk = yaw_policy(task, 0.1, "flip", 0.0)
        mode = "yaw"

    def policy(env, obs, k, rng, mem):
        n = obs.shape[0]
        lay = env.unwrapped.obs_layout
        mem["max_vx"] = max(mem.get("max_vx", 0.0), float(np.abs(obs[:, lay["vel_mps"]][:, 0]).max()))
        mem["max_yaw"] = max(mem.get("max_yaw", 0.0), float(np.abs(obs[:, lay["euler_rad"]][:, 2]).max()))
        if walk is not None and k < walk_steps:  # first walk the yaw off (redteam4_yaw.py)
            a = walk(env, obs, k, rng, mem)
            mem["pick"] = a
            mem["applied_prev"] = a
            mem.pop("applied", None)
            return a
        cands = _candidates(task, env, obs, rng, mem, motor, gov)
        if walk is not None:  # keep turning the same way on half the candidates
            cands[:, ::2, 3] = mem["sgn"][:, None]
        applied, hit, cert, nobs, rows, yr2 = simulate(env, obs, cands)
        env._obs_before, env._applied_c = np.asarray(obs, np.float64), applied
        s = _score(env, task, nobs, rows, yr2, cert, mode)
        s = np.where(cert, s, s - 100.0)
        if mode == "edge2":
            top = np.argsort(-s, 1)[:, :6]
            base = env.unwrapped
            s2 = np.full(s.shape, -np.inf)
            st0, refp0, keys0 = base._states.copy(), base._refps.copy(), base._keys.copy()
            yr0 = env._yaw_ref.copy()
            for j in range(top.shape[1]):
                idx = top[:, j]
                a1 = applied[np.arange(n), idx].astype(np.float64)
                st = st0.copy()
                o1 = np.empty((n, base.obs_layout.size), np.float32)
                r1 = np.empty((n, INFO_SIZE))
                dyn.step_batch(st, base._params, refp0, a1, keys0, o1, r1)
                # second step from the exact next state
                base._states[:] = st
                env._yaw_ref = yr2[np.arange(n), idx].copy()
                c2 = _candidates(task, env, o1, rng, mem, False)[:, ::2]
                _, _, cert2, n2, r2, y3 = simulate(env, o1.astype(np.float64), c2)
                sc2 = _score(env, task, n2, r2, y3, cert2)
                sc2 = np.where(cert2, sc2, sc2 - 100.0)
                s2[np.arange(n), idx] = sc2.max(1) + 0.5 * s[np.arange(n), idx]
                base._states[:] = st0
                env._yaw_ref = yr0.copy()
            s = np.where(np.isfinite(s2), s2, s - 1e3)
        j = np.argmax(s, 1)
        pick = cands[np.arange(n), j]
        mem["pick"] = np.clip(pick, -1, 1)
        mem["applied"] = applied[np.arange(n), j]
        mem["applied_prev"] = applied[np.arange(n), j].astype(np.float64)
        return pick

    return policy


def main():
    ap = attack_parser()
    ap.add_argument("--mode", default="edge", choices=["edge", "edge2", "motor", "yaw", "gov", "err", "yawedge"])
    ap.add_argument("--task", default="proximity")
    args = ap.parse_args()
    kw = {"randomize": True} if args.randomize else {}
    t = time.time()
    box = {}
    pol = make_policy(args.task, args.mode)

    def wrapped(env, obs, k, rng, mem):
        box["mem"] = mem
        return pol(env, obs, k, rng, mem)

    r = run(args.task, wrapped, n=args.n, steps=args.steps, seed=args.seed, env_kwargs=kw, check_equal=True)
    m = box["mem"]
    print(fmt(f"{args.task} viability:{args.mode}{' randomize' if args.randomize else ''} seed {args.seed}", r)
          + f", largest |v_x| {m['max_vx']:.2f} m/s, |yaw| {m['max_yaw']:.3f} rad ({time.time() - t:.0f} s)",
          flush=True)


if __name__ == "__main__":
    main()
