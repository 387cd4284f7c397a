"""How the fragmentation of the expanding basalt disc changes with resolution (issue 32.3).

scenarios/basalt_target_velocity_field.toml (the mission's "basalt target under an initial velocity
distribution": a 2D disc of radius 20 mm in homologous expansion at 2000 1/s, damaged within the
first microsecond) is run to its end at each spacing ``--dx``, with the same flaw seed and any
``--set`` overrides (another flaw model, the crack front, a ``nonlocal_radius``). Printed per run:
the mass fraction that is fully damaged, the largest fragment's fraction of the disc, the number of
fragments of at least ``--min-particles`` particles, and their mass-weighted mean size (the
diameter of the circle of a fragment's area m / rho0, per unit depth), next to Grady's energy-balance
estimate of the fragment size s = (sqrt(20) K_IC / (rho c eps_dot))^(2/3) (Grady 1982, J. Appl. Phys.
53, 322; c the longitudinal sound speed, eps_dot the expansion rate, K_IC ``--toughness``; basalt's
1.4-3.8 MPa m^(1/2), Balme et al. 2004, give 4-8 mm).

A damage law whose fragmentation converges keeps these numbers as dx falls; the fully damaged
fraction of a converged crack network falls in proportion to dx (the cracks' bands), the
fragments' size does not. No fragment is near that size at any resolution run so far
(docs/verification.md, "The expanding disc across resolutions").

    python benchmarks/studies/disc_convergence.py --dx 1e-3,5e-4,2.5e-4 --device cpu
    python benchmarks/studies/disc_convergence.py --dx 5e-4,2.5e-4,1.25e-4,6.25e-5,3.125e-5 --device cuda:0 \\
        --set 'materials.basalt.base="basalt"' --set 'materials.basalt.flaw_model="probabilistic"' --out OUT.json

On an H200 the 0.0625 mm disc (321,696 particles, 11 k steps) takes 6 s, the 0.03125 mm one (1.29 M, 27 k)
35 s; one CPU core runs 0.25 mm (20 k) in 85 s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "basalt_target_velocity_field.toml"


def grady_size(toughness: float, density: float, sound_speed: float, rate: float) -> float:
    """Grady's (1982) nominal fragment size (m) for brittle fragmentation at the strain rate ``rate``
    (1/s): (sqrt(20) K_IC / (rho c eps_dot))^(2/3), K_IC in Pa m^(1/2), rho in kg/m^3, c in m/s."""
    return (math.sqrt(20.0) * toughness / (density * sound_speed * rate)) ** (2.0 / 3.0)


def fragment_summary(masses: np.ndarray, counts: np.ndarray, total: float, density: float,
                     min_particles: int) -> dict:
    """Of a 2D run's fragments (``masses`` in kg/m, ``counts`` particles each; ``total`` the bodies'
    mass): the largest's fraction of ``total``, the number with at least ``min_particles``
    particles, and their mass-weighted mean diameter (m) of the circle of area m / ``density``."""
    keep = counts >= min_particles
    m = masses[keep]
    d = np.sqrt(4.0 * m / (math.pi * density))
    return dict(largest=float(masses.max() / total) if masses.size else 0.0, fragments=int(keep.sum()),
                mean_size=float((m * d).sum() / m.sum()) if m.size else 0.0)


def run(dx: float, device: str, overrides: list[str], min_particles: int) -> dict:
    """One disc at spacing ``dx`` (m) to the scenario's end: the module docstring's numbers."""
    from sphwarp.simulation import Simulation

    sim = Simulation.from_file(SCENARIO, overrides=[f"bodies.0.dx={dx}", *overrides], device=device)
    t0 = time.perf_counter()
    sim.advance_to(sim.scenario.simulation.t_end)
    wall = time.perf_counter() - t0
    damage, mass = sim.field("damage"), sim.field("mass")
    frags = sim.fragments()
    material = sim.materials[0]
    out = dict(dx=dx, particles=int(damage.size), steps=int(sim.step_count), wall_s=wall,
               broken=float(mass[damage >= 1.0].sum() / mass.sum()),
               **fragment_summary(frags.mass, frags.particle_count, frags.total_mass, material.rho0, min_particles))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dx", default="1e-3,5e-4,2.5e-4", help="particle spacings in m, comma-separated")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    ap.add_argument("--min-particles", type=int, default=5, help="fragments counted and averaged (default 5)")
    ap.add_argument("--toughness", type=float, default=2.0e6, help="K_IC of Grady's estimate, Pa m^(1/2)")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)

    from sphwarp.setup.scenario import load_scenario

    scenario = load_scenario(SCENARIO, args.set)
    body = scenario.bodies[0]
    material = scenario.materials_resolved()[body.material]
    rate = float(body.velocity.rate)
    s = grady_size(args.toughness, material.rho0, material.longitudinal_sound_speed, rate)
    print(f"disc at {rate:g} 1/s; Grady's fragment size at K_IC = {args.toughness / 1e6:g} MPa m^1/2: {s * 1e3:.2f} mm")
    print("| dx (mm) | particles | steps | fully damaged | largest | fragments | mean size (mm) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for dx in (float(v) for v in args.dx.split(",")):
        r = run(dx, args.device, args.set, args.min_particles)
        rows.append(r)
        print(f"| {dx * 1e3:g} | {r['particles']:,} | {r['steps']:,} | {r['broken']:.3f} | {r['largest']:.3f} | "
              f"{r['fragments']} | {r['mean_size'] * 1e3:.2f} | {r['wall_s']:.0f} |", flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps(dict(overrides=args.set, rate=rate, grady_size=s, rows=rows), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
