"""The 1D basalt bar of docs/verification.md ("The expanding disc across resolutions"), as run for
journal 2026-12-25n: python bar_1d.py RATE T_END RADII SPACINGS (comma-separated; e.g. 1e3 1e-5 0
2e-4,1e-4,5e-5,2.5e-5). Writes its scenario to a temporary folder; prints, per radius, spacing and seed,
the fully damaged length, the damaged length and the fragments (runs of particles with D < 1)."""
import sys, numpy as np, time, tempfile, os
from sphwarp.simulation import Simulation
T = """
[simulation]
dimension = 1
t_end = {t}
output_interval = {t}
precision = "float64"
seed = {seed}
[sph]
artificial_stress = 0.0
[materials.rock]
base = "basalt"
flaw_model = "probabilistic"
crack_front = 0
nonlocal_radius = {R}
[[bodies]]
name = "bar"
material = "rock"
dx = {dx}
shape = {{ type = "segment", start = -0.01, end = 0.01 }}
velocity = {{ type = "linear", gradient = [[{rate}, 0, 0], [0, 0, 0], [0, 0, 0]] }}
"""
rate=float(sys.argv[1]); t=float(sys.argv[2])
for R in tuple(float(r) for r in sys.argv[3].split(',')):
  for dx in tuple(float(r) for r in sys.argv[4].split(',')):
    for seed in (0,1):
        path = os.path.join(tempfile.mkdtemp(), 'bar.toml')
        open(path,'w').write(T.format(t=t, R=R, dx=dx, rate=rate, seed=seed))
        sim = Simulation.from_file(path, device='cpu'); t0=time.time(); sim.advance_to(t)
        D = sim.field('damage'); x = sim.field('position')[:,0]; o=np.argsort(x); D=D[o]
        broken = D >= 1.0
        # fragments: runs of unbroken particles
        nfrag = np.count_nonzero(np.diff(np.r_[0, (~broken).astype(int)]) == 1)
        print(f"R={R:g} dx={dx:g} seed={seed}: broken length {broken.sum()*dx*1e3:.3f} mm, D>0 {np.count_nonzero(D>0)*dx*1e3:.3f} mm, fragments {nfrag}, mean D {D.mean():.3f}, steps {sim.step_count} {time.time()-t0:.1f}s", flush=True)
