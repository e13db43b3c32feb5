#!/usr/bin/env python3
"""Developer aid: numerically verify assets/robots/panda.xml and iiwa14.xml.

Run:  python3 assets/robots/check_robots.py      (MuJoCo python bindings, numpy)
Exit status is non-zero if any check fails.

Checks
 1. both files load on their own;
 2. forward kinematics of site "ef" (position and orientation) against an
    independent numpy DH implementation at many random configurations, and the
    published q = 0 numbers;
 3. position servos: from q = 0 (Panda: q = 0 clamped into the joint limits)
    reach random / stretched targets within 1e-3 rad after 2 s, and after one
    more second hold still under gravity (drift < 1e-4 rad over the next 1 s,
    |qvel| < 1e-3); servo force within forcerange; a 0.1 rad step settles in
    < 0.5 s; the clamped-servo stability margin (see check_saturation_rule);
 4. stability: 2000 actions x 10 substeps with random targets, no NaN, no
    MuJoCo warnings (bad qacc, instability, contact / constraint overflow);
 5. plain mj_step throughput (informational);
 6. composition smoke test: the robot file <include>d into a scene with a table
    (top at z = 0) and a 4 cm cube; the Panda grasps and lifts the cube, the
    iiwa presses its magnet face onto the cube top (contact exists).
"""
import os
import sys
import time

import mujoco
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
PI = np.pi
FAILS = []


def check(cond, msg):
    print(("  ok   " if cond else "  FAIL ") + msg)
    if not cond:
        FAILS.append(msg)


# ----------------------------------------------------------------- DH helpers
def rotx(a):
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    return T


def rotz(a):
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[0:2, 0:2] = [[c, -s], [s, c]]
    return T


def trans(x, y, z):
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


# Panda, Franka modified DH: (a_{i-1}, d_i, alpha_{i-1})
PANDA_MDH = [(0, 0.333, 0), (0, 0, -PI / 2), (0, 0.316, PI / 2), (0.0825, 0, PI / 2),
             (-0.0825, 0.384, -PI / 2), (0, 0, PI / 2), (0.088, 0, PI / 2)]


def panda_fk(q):
    """Returns (flange, tcp) 4x4 frames."""
    T = np.eye(4)
    for (a, d, al), th in zip(PANDA_MDH, q):
        T = T @ rotx(al) @ trans(a, 0, 0) @ rotz(th) @ trans(0, 0, d)
    flange = T @ trans(0, 0, 0.107)
    tcp = flange @ rotz(-PI / 4) @ trans(0, 0, 0.1034)
    return flange, tcp


# iiwa 14, standard DH: (d_i, a_i, alpha_i)
IIWA_DH = [(0.36, 0, -PI / 2), (0, 0, PI / 2), (0.42, 0, PI / 2), (0, 0, -PI / 2),
           (0.40, 0, -PI / 2), (0, 0, PI / 2), (0.126, 0, 0)]
MAGNET_LEN = 0.04


def iiwa_fk(q):
    """Returns (flange, magnet_face) 4x4 frames."""
    T = np.eye(4)
    for (d, a, al), th in zip(IIWA_DH, q):
        T = T @ rotz(th) @ trans(0, 0, d) @ trans(a, 0, 0) @ rotx(al)
    return T, T @ trans(0, 0, MAGNET_LEN)


ROBOTS = {
    "panda": dict(file="panda.xml", fk=panda_fk, flange_body="hand", nfinger=2,
                  q0_flange=(0.088, 0, 0.926), q0_ef=(0.088, 0, 0.8226),
                  stretched=[[0, 1.5, 0, -0.0698, 0, 1.6, 0],        # reaching forward
                             [1.0, -1.5, 0.5, -0.2, -1.0, 3.0, 2.0],  # reaching back
                             [0, 0.7, 0, -2.5, 0, 3.2, 0.785]]),     # tucked / downward
    "iiwa14": dict(file="iiwa14.xml", fk=iiwa_fk, flange_body="magnet", nfinger=0,
                   q0_flange=(0, 0, 1.306), q0_ef=(0, 0, 1.346),
                   stretched=[[0, 1.5708, 0, 0, 0, 0, 0],            # horizontal
                              [1.0, -2.0, 0.5, 0.1, -1.0, 2.0, 3.0],
                              [0, 1.0, 0, -2.0, 0, 1.0, 0]]),
}


def arm_ids(m):
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"joint{i}") for i in range(1, 8)]
    aid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act{i}") for i in range(1, 8)]
    assert min(jid) >= 0 and min(aid) >= 0, "missing joint/actuator names"
    qadr = np.array([m.jnt_qposadr[j] for j in jid])
    vadr = np.array([m.jnt_dofadr[j] for j in jid])
    lo = np.array([m.jnt_range[j][0] for j in jid])
    hi = np.array([m.jnt_range[j][1] for j in jid])
    return qadr, vadr, np.array(aid), lo, hi


def finger_ids(m):
    out = []
    for side in ("left", "right"):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"finger_{side}")
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act_finger_{side}")
        assert j >= 0 and a >= 0
        out.append((m.jnt_qposadr[j], m.jnt_dofadr[j], a))
    return out


def warnings_total(d):
    return sum(int(d.warning[i].number) for i in range(len(d.warning)))


def check_fk(name, m, cfg, rng):
    d = mujoco.MjData(m)
    qadr, _, _, lo, hi = arm_ids(m)
    ef = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ef")
    fb = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, cfg["flange_body"])
    check(ef >= 0, f"{name}: site 'ef' exists")
    for b in ["base"] + [f"link{i}" for i in range(1, 8)]:
        check(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) >= 0, f"{name}: body '{b}' exists")
    # q = 0 numbers (pure kinematics, limits irrelevant)
    d.qpos[:] = 0
    mujoco.mj_kinematics(m, d)
    fl, tcp = cfg["fk"](np.zeros(7))
    e_fl = np.abs(d.xpos[fb] - cfg["q0_flange"]).max()
    e_ef = np.abs(d.site_xpos[ef] - cfg["q0_ef"]).max()
    check(e_fl < 1e-9 and np.abs(fl[:3, 3] - cfg["q0_flange"]).max() < 1e-9,
          f"{name}: q=0 flange at {np.round(d.xpos[fb], 6)} (err {e_fl:.1e})")
    check(e_ef < 1e-9 and np.abs(tcp[:3, 3] - cfg["q0_ef"]).max() < 1e-9,
          f"{name}: q=0 ef at {np.round(d.site_xpos[ef], 6)} (err {e_ef:.1e})")
    # flange frame orientation = effector frame orientation
    check(np.abs(d.xmat[fb].reshape(3, 3) - fl[:3, :3] @ (rotz(-PI / 4)[:3, :3] if name == "panda" else np.eye(3))).max() < 1e-9,
          f"{name}: q=0 {cfg['flange_body']} body orientation matches DH")
    # random configurations
    n = 1000
    ep = eo = 0.0
    for _ in range(n):
        q = rng.uniform(lo, hi)
        d.qpos[:] = 0
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        _, T = cfg["fk"](q)
        ep = max(ep, np.abs(d.site_xpos[ef] - T[:3, 3]).max())
        eo = max(eo, np.abs(d.site_xmat[ef].reshape(3, 3) - T[:3, :3]).max())
    check(ep < 1e-6, f"{name}: FK ef position max err over {n} random q = {ep:.2e} m")
    check(eo < 1e-6, f"{name}: FK ef orientation max err over {n} random q = {eo:.2e}")
    return ep, eo


def settle_time(err_hist, tol, dt):
    """first time after which all errors stay below tol."""
    bad = np.where(err_hist >= tol)[0]
    return 0.0 if len(bad) == 0 else (bad[-1] + 1) * dt


def check_servo(name, m, cfg, rng):
    qadr, vadr, aid, lo, hi = arm_ids(m)
    fingers = finger_ids(m) if cfg["nfinger"] else []
    margin = 0.05 * (hi - lo)
    targets = [np.array(t) for t in cfg["stretched"]]
    targets += [rng.uniform(lo + margin, hi - margin) for _ in range(20)]
    dt = m.opt.timestep
    worst_err = worst_drift = worst_vel = worst_t = 0.0
    for k, tgt in enumerate(targets):
        tgt = np.clip(tgt, lo + 1e-3, hi - 1e-3)
        d = mujoco.MjData(m)
        d.qpos[qadr] = np.clip(0.0, lo, hi)   # q = 0, clamped into the limits
        d.ctrl[aid] = tgt
        for (fq, fv, fa) in fingers:
            d.qpos[fq] = 0.04
            d.ctrl[fa] = 0.02
        mujoco.mj_forward(m, d)
        n1 = int(round(2.0 / dt))
        hist = np.empty(n1)
        maxtau = np.zeros(7)
        for i in range(n1):
            mujoco.mj_step(m, d)
            hist[i] = np.abs(d.qpos[qadr] - tgt).max()
            maxtau = np.maximum(maxtau, np.abs(d.actuator_force[aid]))
        err = hist[-1]
        ts = settle_time(hist, 1e-3, dt)
        n2 = int(round(1.0 / dt))
        for i in range(n2):             # let the exponential tail finish
            mujoco.mj_step(m, d)
        q1 = d.qpos[qadr].copy()
        for i in range(n2):             # hold test: 1 s, servo only, gravity on
            mujoco.mj_step(m, d)
        drift = np.abs(d.qpos[qadr] - q1).max()
        vel = np.abs(d.qvel[vadr]).max()
        ferr = max([abs(d.qpos[fq] - 0.02) for (fq, _, _) in fingers], default=0.0)
        tau_ok = np.all(maxtau <= np.abs(m.actuator_forcerange[aid, 1]) + 1e-9)
        ok = err < 1e-3 and drift < 1e-4 and vel < 1e-3 and ferr < 1e-3 and tau_ok
        check(ok, f"{name}: servo target {k}: err {err:.1e} rad, settled<1e-3 after {ts:.2f} s, "
                  f"drift {drift:.1e}, |qvel| {vel:.1e}" + (f", finger err {ferr:.1e}" if fingers else ""))
        worst_err, worst_drift = max(worst_err, err), max(worst_drift, drift)
        worst_vel, worst_t = max(worst_vel, vel), max(worst_t, ts)
    # small step response (typical action-to-action change)
    d = mujoco.MjData(m)
    q0 = 0.5 * (lo + hi)
    d.qpos[qadr] = q0
    d.ctrl[aid] = q0 + 0.1
    for (fq, _, fa) in fingers:
        d.ctrl[fa] = 0.0
    n1 = int(round(1.0 / dt))
    hist = np.empty(n1)
    for i in range(n1):
        mujoco.mj_step(m, d)
        hist[i] = np.abs(d.qpos[qadr] - (q0 + 0.1)).max()
    ts_small = settle_time(hist, 1e-3, dt)
    check(ts_small < 0.5, f"{name}: 0.1 rad step on all joints settles < 1e-3 rad after {ts_small:.3f} s")
    return worst_err, worst_drift, worst_vel, worst_t, ts_small


def check_stability(name, m, rng, nact=2000, nsub=10):
    qadr, vadr, aid, lo, hi = arm_ids(m)
    fingers = finger_ids(m) if m.nu > 7 else []
    d = mujoco.MjData(m)
    d.qpos[qadr] = np.clip(0.0, lo, hi)
    mujoco.mj_forward(m, d)
    maxv = 0.0
    for k in range(nact):
        if k % 5 == 0:          # new random target every 5 actions, some every action
            tgt = rng.uniform(lo, hi)
        else:
            tgt = np.clip(tgt + rng.normal(0, 0.05, 7), lo, hi)
        d.ctrl[aid] = tgt
        for (_, _, fa) in fingers:
            d.ctrl[fa] = rng.uniform(0, 0.04)
        for _ in range(nsub):
            mujoco.mj_step(m, d)
        maxv = max(maxv, np.abs(d.qvel).max())
        if not np.all(np.isfinite(d.qpos)) or not np.all(np.isfinite(d.qacc)):
            break
    finite = np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    nw = warnings_total(d)
    check(finite and nw == 0,
          f"{name}: {nact} actions x {nsub} substeps (dt={m.opt.timestep:.6f}): finite={finite}, "
          f"warnings={nw}, max |qvel|={maxv:.2f}")


def check_saturation_rule(name, m, rng):
    """MuJoCo drops a servo's -kv term from the implicit integrator while its force
    is clamped by forcerange (mjd_actuator_vel). The explicit kv term is then
    stable only if M_jj + armature + dt*damping > kv*dt, otherwise a saturated
    servo can lock into a +-forcerange chatter (period-2 velocity flip) and stay
    off target. Check the margin over random configurations."""
    _, vadr, aid, lo, hi = arm_ids(m)
    dofs = list(vadr) + [m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in range(m.nu) if a not in aid]
    acts = list(aid) + [a for a in range(m.nu) if a not in aid]
    d = mujoco.MjData(m)
    M = np.zeros((m.nv, m.nv))
    qadr = arm_ids(m)[0]
    worst = np.inf
    for _ in range(300):
        d.qpos[qadr] = rng.uniform(lo, hi)
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)            # includes armature
        for dof, a in zip(dofs, acts):
            kv = -m.actuator_biasprm[a, 2]
            ratio = (M[dof, dof] + m.opt.timestep * m.dof_damping[dof]) / (kv * m.opt.timestep)
            worst = min(worst, ratio)
    check(worst > 1.05, f"{name}: min (M_jj + dt*damping) / (kv*dt) = {worst:.2f} (> 1 needed "
                        f"so clamped servos do not chatter)")


SCENE = """<mujoco model="scene">
  <include file="{robot}"/>
  <worldbody>
    <geom name="table" type="box" size="1 1 0.02" pos="0.3 0 -0.02"/>
    <body name="cube" pos="{cx} 0 0.02"><freejoint/>
      <geom name="cube" type="box" size="0.02 0.02 0.02" mass="0.1"/></body>
  </worldbody>
</mujoco>"""


def ik(m, d, qadr, vadr, pos, R, q_init, iters=300):
    """damped least squares on site ef position + orientation (kinematics only)."""
    ef = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ef")
    lo, hi = m.jnt_range[:7, 0], m.jnt_range[:7, 1]
    q = np.array(q_init, float)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(iters):
        d.qpos[qadr] = q
        mujoco.mj_forward(m, d)
        Rc = d.site_xmat[ef].reshape(3, 3)
        e = np.concatenate([pos - d.site_xpos[ef],
                            0.5 * sum(np.cross(Rc[:, i], R[:, i]) for i in range(3))])
        if np.abs(e).max() < 1e-7:
            break
        mujoco.mj_jacSite(m, d, jp, jr, ef)
        J = np.vstack([jp, jr])[:, vadr]
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), e), lo, hi)
    return q, np.abs(e).max()


def run_to(m, d, aid, q_from, q_to, seconds, extra=None):
    n = int(round(seconds / m.opt.timestep))
    for i in range(n):
        a = min(1.0, (i + 1) / (0.7 * n))          # linear ramp, then hold
        d.ctrl[aid] = (1 - a) * q_from + a * q_to
        if extra:
            extra(d)
        mujoco.mj_step(m, d)


def contact_pairs(m, d):
    return {tuple(sorted((m.geom(c.geom1).name, m.geom(c.geom2).name))) for c in d.contact[:d.ncon]}


def check_scene(name):
    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])   # tool z down
    cx = 0.5 if name == "panda" else 0.6
    xml = SCENE.format(robot=os.path.join(HERE, ROBOTS[name]["file"]), cx=cx)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    qadr, vadr, aid, lo, hi = arm_ids(m)
    cube = m.body("cube")
    seed = np.array([0, 0.3, 0, -2.0, 0, 2.3, 0.785]) if name == "panda" else np.array([0, 0.6, 0, -1.4, 0, 1.1, 0])
    if name == "panda":
        q_pre, e1 = ik(m, d, qadr, vadr, np.array([cx, 0, 0.15]), down, seed)
        q_grasp, e2 = ik(m, d, qadr, vadr, np.array([cx, 0, 0.025]), down, q_pre)
        q_lift, e3 = ik(m, d, qadr, vadr, np.array([cx, 0, 0.25]), down, q_grasp)
        check(max(e1, e2, e3) < 1e-5, f"{name} scene: IK converged ({max(e1, e2, e3):.1e})")
        fingers = finger_ids(m)
        mujoco.mj_resetData(m, d)
        d.qpos[qadr] = q_pre
        for (fq, _, fa) in fingers:
            d.qpos[fq] = 0.04
            d.ctrl[fa] = 0.04
        d.ctrl[aid] = q_pre
        mujoco.mj_forward(m, d)
        run_to(m, d, aid, q_pre, q_pre, 0.3)
        run_to(m, d, aid, q_pre, q_grasp, 1.5)
        def close(dd):
            for (_, _, fa) in fingers:
                dd.ctrl[fa] = 0.0
        run_to(m, d, aid, q_grasp, q_grasp, 0.7, close)
        pads = contact_pairs(m, d)
        run_to(m, d, aid, q_grasp, q_lift, 2.0, close)
        z = d.xpos[cube.id][2]
        opening = d.qpos[fingers[0][0]]
        off = np.linalg.norm(d.xpos[cube.id] - d.site("ef").xpos)
        check(("cube", "panda_pad_left") in pads and ("cube", "panda_pad_right") in pads,
              f"{name} scene: both finger pads touch the cube when closed")
        check(z > 0.2 and off < 0.02 and abs(opening - 0.02) < 2e-3,
              f"{name} scene: cube lifted to z={z:.3f} m, {off * 1000:.1f} mm from ef, "
              f"finger opening {opening * 1000:.1f} mm")
    else:
        q_pre, e1 = ik(m, d, qadr, vadr, np.array([cx, 0, 0.2]), down, seed)
        q_touch, e2 = ik(m, d, qadr, vadr, np.array([cx, 0, 0.038]), down, q_pre)
        check(max(e1, e2) < 1e-5, f"{name} scene: IK converged ({max(e1, e2):.1e})")
        mujoco.mj_resetData(m, d)
        d.qpos[qadr] = q_pre
        d.ctrl[aid] = q_pre
        mujoco.mj_forward(m, d)
        run_to(m, d, aid, q_pre, q_touch, 1.5)
        pairs = contact_pairs(m, d)
        check(("cube", "iiwa_magnet_face") in pairs and all("table" not in p or "cube" in p for p in pairs),
              f"{name} scene: magnet face presses the cube top, no arm-table contact ({sorted(pairs)})")
    ok = np.all(np.isfinite(d.qpos)) and warnings_total(d) == 0
    check(ok, f"{name} scene: no NaN / warnings")


def steps_per_second(m, n=20000):
    d = mujoco.MjData(m)
    qadr, _, aid, lo, hi = arm_ids(m)
    d.qpos[qadr] = np.clip(0.0, lo, hi)
    d.ctrl[aid] = 0.5 * (lo + hi)
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    return n / (time.perf_counter() - t)


def main():
    rng = np.random.default_rng(1234)
    print(f"mujoco {mujoco.__version__}")
    for name, cfg in ROBOTS.items():
        print(f"== {name}")
        path = os.path.join(HERE, cfg["file"])
        try:
            m = mujoco.MjModel.from_xml_path(path)
        except Exception as e:  # noqa: BLE001
            check(False, f"{name}: load {path}: {e}")
            continue
        check(True, f"{name}: loads (nq={m.nq}, nu={m.nu}, ngeom={m.ngeom}, "
                    f"mass={m.body_mass.sum():.3f} kg incl. base)")
        check_fk(name, m, cfg, rng)
        check_servo(name, m, cfg, rng)
        check_saturation_rule(name, m, rng)
        check_stability(name, m, rng)
        print(f"  info {name}: {steps_per_second(m):,.0f} mj_step/s (dt={m.opt.timestep:.6f})")
        check_scene(name)
    if FAILS:
        print(f"\n{len(FAILS)} check(s) FAILED")
        sys.exit(1)
    print("\nall checks passed")


if __name__ == "__main__":
    main()
