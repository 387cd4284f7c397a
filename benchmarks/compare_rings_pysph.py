"""Colliding rings: final shapes and kinetic-energy history of sphwarp beside PySPH's example.

    OMP_NUM_THREADS=2 python rings.py --openmp -d PYSPH_OUT --pfreq 500   # PySPH's rings example
    python benchmarks/compare_rings_pysph.py PYSPH_OUT OUT.png          # sphwarp, same times
"""
import glob
import sys

import numpy as np
import matplotlib; matplotlib.use("Agg"); import matplotlib.pyplot as plt
from pysph.solver.utils import load
out_dir, png = sys.argv[1], sys.argv[2]
files = sorted(glob.glob(f"{out_dir}/*.hdf5") + glob.glob(f"{out_dir}/*.npz"), key=lambda f: int(f.split("_")[-1].split(".")[0]))
ke_p = []
for f in files:
    d = load(f); pa = d["arrays"]["solid"]; t = d["solver_data"]["t"]
    ke_p.append((t, 0.5*np.sum(pa.m*(pa.u**2 + pa.v**2))))
last = load(files[-1])["arrays"]["solid"]
from sphwarp.simulation import Simulation
sim = Simulation.from_file(__import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios/colliding_rings.toml", device="cpu")
ke_s = [(0.0, sim.diagnostics()["kinetic_energy"])]
for t, _ in ke_p[1:]:
    sim.advance_to(t); ke_s.append((t, sim.diagnostics()["kinetic_energy"]))
x = sim.field("position")
fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
ax[0].scatter(last.x, last.y, s=0.3); ax[0].set_title(f"PySPH, t = {ke_p[-1][0]*1e6:.0f} us"); ax[0].set_aspect("equal")
ax[1].scatter(x[:,0], x[:,1], s=0.3); ax[1].set_title(f"sphwarp, t = {sim.time*1e6:.0f} us"); ax[1].set_aspect("equal")
kp, ks = np.array(ke_p), np.array(ke_s)
ax[2].plot(kp[:,0]*1e6, kp[:,1], "o-", label="PySPH"); ax[2].plot(ks[:,0]*1e6, ks[:,1], "s-", label="sphwarp"); ax[2].set_xlabel("t (us)"); ax[2].set_ylabel("kinetic energy (J/m)"); ax[2].legend()
fig.savefig(png, dpi=90)
for (t, a), (_, b) in zip(ke_p, ke_s): print(f"t={t*1e6:5.1f} us  KE PySPH {a:8.3f}  sphwarp {b:8.3f}")
