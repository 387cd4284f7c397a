"""The disc runs of journal 2026-12-25n as made on the H200 (OUT: where disc.json goes):
python disc_runs.py VARIANTS SPACINGS [RATE [OVERRIDES...]], e.g. explicit,prob_nofront 5e-4,2.5e-4.
benchmarks/studies/disc_convergence.py is the maintained form of it."""
import sys, time, json, os, numpy as np
out=[]
from sphwarp.simulation import Simulation
variants = {
  "explicit": [],
  "prob_nofront": ['materials.basalt.base="basalt"', 'materials.basalt.flaw_model="probabilistic"', 'materials.basalt.crack_front=0'],
  "prob_gate2": ['materials.basalt.base="basalt"', 'materials.basalt.flaw_model="probabilistic"', 'materials.basalt.fracture_toughness=2e6'],
  "prob_front": ['materials.basalt.base="basalt"', 'materials.basalt.flaw_model="probabilistic"'],
}
names = sys.argv[1].split(','); dxs = [float(v) for v in sys.argv[2].split(',')]
rate = sys.argv[3] if len(sys.argv) > 3 else "2000.0"
extra = sys.argv[4:] 
for name in names:
    for dx in dxs:
        ov = variants[name] + [f"bodies.0.dx={dx}", f"bodies.0.velocity.rate={rate}"] + extra
        sim = Simulation.from_file("scenarios/basalt_target_velocity_field.toml", overrides=ov, device="cuda:0")
        t0 = time.time(); sim.advance_to(sim.scenario.simulation.t_end)
        D = sim.field("damage"); fr = sim.fragments()
        print(f"{name} dx={dx:g}: N={len(D)} broken {np.mean(D>=1):.3f} meanD {D.mean():.3f} largest {fr.largest_fraction:.3f} n_frag {len(fr.mass)} steps {sim.step_count} {time.time()-t0:.0f}s", flush=True)
        out.append(dict(variant=name, dx=dx, n=int(len(D)), broken=float(np.mean(D>=1)), mean_damage=float(D.mean()), largest=float(fr.largest_fraction), fragments=int(len(fr.mass)), masses=sorted([float(m) for m in fr.mass], reverse=True)[:2000], total_mass=float(fr.total_mass), steps=int(sim.step_count), wall=time.time()-t0))
        json.dump(out, open(os.path.join(os.environ.get("OUT","."), "disc.json"), "w"))
