#!/usr/bin/env python3
"""The skin's physics in stock MuJoCo (the `mujoco==3.17.0` wheel), independent of facetwin's own settle:
gravity sag, history (the same command settled from neutral and after another), settle time by plain
stepping, and per facial actuator at full command: peak skin motion in the image plane (y, z) and in 3D,
the physics vertices moving more than 25 % of the peak, and the grip's lag behind its pad.

Usage: scripts/skin_physics_report.py MODEL.xml [HISTORY_COMMANDS=20] [--no-actuators]
Env SEED (default 2026) seeds the random commands. Plain stepping to 1 µm a step; no Anderson mixing.
"""
import sys, time, numpy as np, mujoco
NEUTRAL = [0.0]*23 + [0.5,0.5,0.0,0.0,0.0,0.5,0.5,0.5,0.5]
def load(xml):
    m = mujoco.MjModel.from_xml_path(xml); d = mujoco.MjData(m); return m, d
def setcmd(m, d, a):
    lo = m.actuator_ctrlrange[:,0]; hi = m.actuator_ctrlrange[:,1]
    d.ctrl[:] = lo + np.asarray(a)*(hi-lo)
def settle(m, d, tol=1e-6, maxs=4000):
    prev = d.flexvert_xpos.copy(); t0=time.perf_counter()
    for k in range(maxs):
        mujoco.mj_step(m, d)
        x = d.flexvert_xpos
        if np.abs(x-prev).max() < tol and k > 5: return k, time.perf_counter()-t0
        prev = x.copy()
    return -1, time.perf_counter()-t0
def worst(a,b): return np.linalg.norm(a-b,axis=1).max()
def main(xml, n_hist=20, full=True):
    m, d = load(xml)
    setcmd(m,d,NEUTRAL); k,_=settle(m,d); X0=d.flexvert_xpos.copy(); s0 = mujoco.MjData(m); mujoco.mj_copyData(s0,m,d)
    m2,d2 = load(xml); m2.opt.gravity[:]=0; setcmd(m2,d2,NEUTRAL); settle(m2,d2)
    print(f"nvert {m.nflexvert} sag_mm {1e3*worst(X0,d2.flexvert_xpos):.3f}")
    import os; rng = np.random.default_rng(int(os.environ.get("SEED","2026"))); H=[]; T=[]
    for i in range(n_hist):
        a = list(rng.random(23)) + NEUTRAL[23:]; b = list(rng.random(23)) + NEUTRAL[23:]
        mujoco.mj_copyData(d,m,s0); setcmd(m,d,a); k,t=settle(m,d); T.append(t); A=d.flexvert_xpos.copy()
        mujoco.mj_copyData(d,m,s0); setcmd(m,d,b); settle(m,d); setcmd(m,d,a); k2,_=settle(m,d)
        H.append(worst(A,d.flexvert_xpos)); 
        if k<0 or k2<0: print("  no converge", i)
    H=np.sort(H); print(f"history p90 {1e3*H[int(len(H)*.9)-1]:.3f} max {1e3*H[-1]:.3f} mm; settle ms median {1e3*np.median(T):.0f}")
    if not full: return
    names=[mujoco.mj_id2name(m,mujoco.mjtObj.mjOBJ_ACTUATOR,i) for i in range(23)]
    for i,nm in enumerate(names):
        if nm.endswith('_r'): continue
        a=list(NEUTRAL); a[i]=1.0; mujoco.mj_copyData(d,m,s0); setcmd(m,d,a); settle(m,d)
        D=d.flexvert_xpos-X0; ip=np.linalg.norm(D[:,1:],axis=1); full3=np.linalg.norm(D,axis=1)
        pk=ip.max(); n25=(full3>0.25*full3.max()).sum()
        eq=[j for j in range(m.neq) if mujoco.mj_id2name(m,mujoco.mjtObj.mjOBJ_EQUALITY,j)==f"grip_{nm}"]
        lag=float('nan')
        if eq:
            j=eq[0]; b1=m.eq_obj1id[j]; b2=m.eq_obj2id[j]; lag=1e3*np.linalg.norm(d.xpos[b1]-d.xpos[b2])
        print(f"  {nm:22s} inplane_peak {1e3*pk:5.1f} mm  3d_peak {1e3*full3.max():5.1f}  n>25% {n25:3d}  grip_lag {lag:.2f}")
if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 20, "--no-actuators" not in sys.argv)
