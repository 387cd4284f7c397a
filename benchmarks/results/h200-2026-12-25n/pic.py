import numpy as np, matplotlib; matplotlib.use("Agg"); import matplotlib.pyplot as plt
from sphwarp.simulation import Simulation
runs = [("local explicit flaws, dx 0.25 mm", ["bodies.0.dx=2.5e-4"]),
        ("nonlocal R = 0.5 mm, dx 0.25 mm", ["bodies.0.dx=2.5e-4", 'materials.basalt.base="basalt"', 'materials.basalt.flaw_model="probabilistic"', "materials.basalt.crack_front=0", "materials.basalt.nonlocal_radius=5e-4"]),
        ("local explicit flaws, dx 0.5 mm", ["bodies.0.dx=5e-4"])]
fig, axes = plt.subplots(1, 3, figsize=(15, 5.2))
for ax, (title, ov) in zip(axes, runs):
    sim = Simulation.from_file("/work/main/scenarios/basalt_target_velocity_field.toml", overrides=ov, device="cpu")
    sim.advance_to(sim.scenario.simulation.t_end)
    x = sim.field("position"); D = sim.field("damage"); fr = sim.fragments()
    sc = ax.scatter(x[:, 0] * 1e3, x[:, 1] * 1e3, c=D, s=0.3 if len(D) > 10000 else 1.5, cmap="inferno_r", vmin=0, vmax=1)
    ax.set_title(f"{title}\nfully damaged {np.mean(D>=1):.2f}, largest fragment {fr.largest_fraction:.3f}")
    ax.set_aspect("equal"); ax.set_xlabel("x (mm)"); ax.set_ylabel("y (mm)")
fig.colorbar(sc, ax=axes, label="damage D", shrink=0.8)
fig.savefig("/tmp/pic/disc_damage.png", dpi=110)
print("ok")
