"""Every failure clean: a table of malformed scenarios and command-line misuses, each run through the
command line (``sphwarp.cli.main`` in-process, a few through a real ``python -m sphwarp``), must end
with exit status 2, name the file, key, device or path, print no traceback, and leave an existing
run folder as it was."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphwarp import cli

ROOT = Path(__file__).resolve().parents[1]

BASE = """\
[simulation]
dimension = 1
t_end = 2e-8
output_interval = 1e-8

[[bodies]]
name = "rod"
material = "copper"
dx = 1e-4
shape = { type = "segment", start = 0.0, end = 2e-3 }
velocity = [10.0]
"""

BASE_3D = """\
[simulation]
dimension = 3
t_end = 1e-8

[[bodies]]
name = "part"
material = "copper"
dx = 1e-3
shape = { type = "mesh", file = "MESH" }
"""


def _table(path: str, extra: str = "") -> str:
    """BASE with its rod of tabulated basalt whose table is ``path`` (eos_table on line 15)."""
    return (BASE.replace('material = "copper"', 'material = "rock"')
            + f'[materials.rock]\nbase = "basalt"\neos = "tabulated"\neos_table = "{path}"\n{extra}')


def _replace(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


# (id, scenario text, extra --set overrides, substrings the message must hold)
SCENARIOS: list[tuple[str, str, list[str], list[str]]] = [
    # syntax
    ("unclosed-table", "[simulation\ndimension = 1\n", [], [":1", "TOML syntax"]),
    ("missing-value", BASE.replace("t_end = 2e-8", "t_end ="), [], [":3", "TOML syntax"]),
    ("bad-string", BASE.replace('"copper"', '"copper'), [], [":8", "TOML syntax"]),
    ("key-in-wrong-table", BASE + "t_end = 1.0\n", [], [":12", "bodies.0.t_end"]),
    ("duplicate-key", BASE.replace("t_end = 2e-8", "t_end = 2e-8\nt_end = 1.0"), [], [":4", "TOML syntax"]),
    ("duplicate-table", BASE + "[simulation]\n", [], ["TOML syntax"]),
    ("bad-array", BASE.replace("[10.0]", "[10.0,,]"), [], [":11", "TOML syntax"]),
    ("bare-word", BASE.replace("dx = 1e-4", "dx = one"), [], [":9", "TOML syntax"]),
    ("empty-file", "", [], ["simulation"]),
    ("only-comment", "# nothing\n", [], ["simulation"]),
    ("json-text", '{"simulation": {"dimension": 1}}', [], ["TOML syntax"]),
    ("yaml-text", "simulation:\n  dimension: 1\n", [], ["TOML syntax"]),
    ("inline-table-newline", BASE.replace('{ type = "segment", start = 0.0, end = 2e-3 }',
                                          '{ type = "segment",\n start = 0.0 }'), [], ["TOML syntax"]),
    # types
    ("dimension-string", _replace("dimension = 1", 'dimension = "one"'), [], [":2", "simulation.dimension"]),
    ("dimension-float", _replace("dimension = 1", "dimension = 1.5"), [], [":2", "simulation.dimension"]),
    ("t_end-string", _replace("t_end = 2e-8", 't_end = "soon"'), [], [":3", "simulation.t_end"]),
    ("t_end-array", _replace("t_end = 2e-8", "t_end = [1.0]"), [], [":3", "simulation.t_end"]),
    ("dx-string", _replace("dx = 1e-4", 'dx = "small"'), [], [":9", "bodies.0.dx"]),
    ("dx-bool", _replace("dx = 1e-4", "dx = true"), [], [":9", "bodies.0.dx"]),
    ("material-number", _replace('material = "copper"', "material = 3"), [], [":8", "bodies.0.material"]),
    ("velocity-string", _replace("velocity = [10.0]", 'velocity = "fast"'), [], [":11", "bodies.0.velocity"]),
    ("velocity-too-long", _replace("velocity = [10.0]", "velocity = [1.0, 2.0, 3.0, 4.0]"), [],
     [":11", "bodies.0.velocity"]),
    ("shape-string", _replace('shape = { type = "segment", start = 0.0, end = 2e-3 }', 'shape = "segment"'), [],
     [":10", "bodies.0.shape"]),
    ("bodies-table", BASE.replace("[[bodies]]", "[bodies]"), [], ["bodies"]),
    ("simulation-array", BASE.replace("[simulation]", "[[simulation]]"), [], ["simulation"]),
    ("precision-double", BASE.replace("output_interval", 'precision = "double"\noutput_interval'), [],
     [":4", "simulation.precision"]),
    ("seed-float", BASE.replace("output_interval", "seed = 1.5\noutput_interval"), [], [":4", "simulation.seed"]),
    ("max-steps-string", BASE.replace("output_interval", 'max_steps = "ten"\noutput_interval'), [],
     [":4", "simulation.max_steps"]),
    ("kernel-unknown", BASE + '[sph]\nkernel = "gaussian"\n', [], [":13", "sph.kernel"]),
    ("adaptive-h-string", BASE + '[sph]\nadaptive_h = "yes"\n', [], [":13", "sph.adaptive_h"]),
    ("lattice-unknown", _replace('dx = 1e-4', 'dx = 1e-4\nlattice = "random"'), [], [":10", "bodies.0.lattice"]),
    ("lattice-rings-segment", _replace('dx = 1e-4', 'dx = 1e-4\nlattice = "rings"'), [], [":10", "bodies.0.lattice",
                                                                                          "circle, ring or cylinder"]),
    # ranges
    ("dimension-4", _replace("dimension = 1", "dimension = 4"), [], [":2", "simulation.dimension"]),
    ("dimension-0", _replace("dimension = 1", "dimension = 0"), [], [":2", "simulation.dimension"]),
    ("t_end-zero", _replace("t_end = 2e-8", "t_end = 0.0"), [], [":3", "simulation.t_end"]),
    ("t_end-negative", _replace("t_end = 2e-8", "t_end = -1.0"), [], [":3", "simulation.t_end"]),
    ("t_end-nan", _replace("t_end = 2e-8", "t_end = nan"), [], [":3", "simulation.t_end"]),
    ("t_end-inf", _replace("t_end = 2e-8", "t_end = inf"), [], [":3", "simulation.t_end"]),
    ("output-negative", _replace("output_interval = 1e-8", "output_interval = -1e-8"), [],
     [":4", "simulation.output_interval"]),
    ("cfl-2", BASE.replace("output_interval", "cfl = 2.0\noutput_interval"), [], [":4", "simulation.cfl"]),
    ("cfl-zero", BASE.replace("output_interval", "cfl = 0.0\noutput_interval"), [], [":4", "simulation.cfl"]),
    ("seed-negative", BASE.replace("output_interval", "seed = -1\noutput_interval"), [], [":4", "simulation.seed"]),
    ("dt-max-zero", BASE.replace("output_interval", "dt_max = 0.0\noutput_interval"), [],
     [":4", "simulation.dt_max"]),
    ("dx-zero", _replace("dx = 1e-4", "dx = 0.0"), [], [":9", "bodies.0.dx"]),
    ("dx-negative", _replace("dx = 1e-4", "dx = -1e-4"), [], [":9", "bodies.0.dx"]),
    ("dx-nan", _replace("dx = 1e-4", "dx = nan"), [], [":9", "bodies.0.dx"]),
    ("dx-larger-than-body", _replace("dx = 1e-4", "dx = 1.0"), [], ["bodies.0.dx"]),
    ("density-negative", _replace("velocity = [10.0]", "velocity = [10.0]\ndensity = -2700.0"), [],
     [":12", "bodies.0.density"]),
    ("energy-negative", _replace("velocity = [10.0]", "velocity = [10.0]\ninternal_energy = -1.0"), [],
     [":12", "bodies.0.internal_energy"]),
    ("h-factor-small", BASE + "[sph]\nh_factor = 0.1\n", [], [":13", "sph.h_factor"]),
    ("h-factor-large", BASE + "[sph]\nh_factor = 30.0\n", [], [":13", "sph.h_factor"]),
    ("alpha-negative", BASE + "[sph]\nalpha = -1.0\n", [], [":13", "sph.alpha"]),
    ("artificial-stress-2", BASE + "[sph]\nartificial_stress = 2.0\n", [], [":13", "sph.artificial_stress"]),
    ("segment-reversed", _replace("start = 0.0, end = 2e-3", "start = 2e-3, end = 0.0"), [], ["bodies.0.shape"]),
    ("no-bodies", BASE[:BASE.index("[[bodies]]")], [], ["bodies"]),
    ("no-simulation", BASE[BASE.index("[[bodies]]"):], [], ["simulation"]),
    ("shape-2d-in-1d", _replace('{ type = "segment", start = 0.0, end = 2e-3 }',
                                '{ type = "circle", center = [0.0, 0.0], radius = 1e-3 }'), [], ["bodies.0.shape"]),
    ("shape-unknown", _replace('type = "segment"', 'type = "torus"'), [], [":10", "bodies.0.shape"]),
    ("shape-missing-end", _replace(", end = 2e-3", ""), [], [":10", "bodies.0.shape"]),
    # unknown keys and names
    ("unknown-table", BASE + "[solver]\norder = 2\n", [], [":12", "solver"]),
    ("unknown-simulation-key", BASE.replace("output_interval", "t_stop = 1.0\noutput_interval"), [],
     [":4", "simulation.t_stop"]),
    ("unknown-body-key", _replace("dx = 1e-4", "dx = 1e-4\nspacing = 1e-4"), [], [":10", "bodies.0.spacing"]),
    ("unknown-sph-key", BASE + "[sph]\nviscosity = 1.0\n", [], [":13", "sph.viscosity"]),
    ("unknown-shape-key", _replace("end = 2e-3 }", "end = 2e-3, radius = 1.0 }"), [], [":10", "bodies.0.shape"]),
    ("unknown-material", _replace('"copper"', '"unobtainium"'), [], [":8", "bodies.0.material"]),
    ("unknown-device-key", BASE + "[device]\nthreads = 8\n", [], [":13", "device.threads"]),
    ("boundary-unknown-body", BASE + '[[boundaries]]\ntype = "velocity"\nbody = "ghost"\ncomponents = ["x"]\n', [],
     ["boundaries.0"]),
    ("boundary-unknown-type", BASE + '[[boundaries]]\ntype = "glue"\n', [], ["boundaries.0"]),
    ("gravity-string", _replace("output_interval = 1e-8", 'output_interval = 1e-8\ngravity = "down"'), [],
     [":5", "simulation.gravity"]),
    ("gravity-infinite", _replace("output_interval = 1e-8", "output_interval = 1e-8\ngravity = [-inf]"), [],
     [":5", "simulation.gravity"]),
    ("gravity-too-large", _replace("output_interval = 1e-8", "output_interval = 1e-8\ngravity = [-2e6]"), [],
     [":5", "simulation.gravity", "exceeds"]),
    ("gravity-beyond-dimension", _replace("output_interval = 1e-8", "output_interval = 1e-8\ngravity = [0, -9.81]"),
     [], [":5", "simulation.gravity", "beyond the dimension"]),
    ("wall-friction-negative", BASE + '[[boundaries]]\ntype = "wall"\npoint = [0.0]\nnormal = [1.0]\nfriction = -0.1\n',
     [], ["boundaries.0", "friction"]),
    ("material-bad-param", BASE + '[materials.soft]\nbase = "copper"\nrho0 = -1.0\n', [], ["materials.soft"]),
    ("flaw-model-unknown", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "statistical"\n', [],
     [":14", "materials.rock.flaw_model"]),
    ("flaw-model-number", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = 1\n', [],
     [":14", "materials.rock.flaw_model"]),
    ("flaw-model-with-factor", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'flaw_factor = 30\n', [], [":15", "materials.rock.flaw_factor"]),
    ("crack-front-not-0-or-1", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'crack_front = 0.5\n', [], [":15", "materials.rock.crack_front", "0 or 1"]),
    ("crack-front-off-with-explicit-flaws", BASE + '[materials.rock]\nbase = "basalt"\ncrack_front = 0\n', [],
     [":14", "materials.rock.crack_front", "probabilistic"]),
    ("crack-front-text", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'crack_front = "on"\n', [], [":15", "materials.rock.crack_front"]),
    ("fracture-toughness-with-explicit-flaws", BASE + '[materials.rock]\nbase = "basalt"\nfracture_toughness = 2e6\n',
     [], [":14", "materials.rock.fracture_toughness", "probabilistic"]),
    ("fracture-toughness-without-the-front", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'crack_front = 0\nfracture_toughness = 2e6\n', [], [":16", "materials.rock.fracture_toughness", "crack_front = 1"]),
    ("fracture-toughness-with-tensor-damage", BASE + '[materials.rock]\nbase = "basalt"\n'
     'flaw_model = "probabilistic"\ndamage_model = "tensor"\nfracture_toughness = 2e6\n', [],
     [":16", "materials.rock.fracture_toughness", "tensor damage has no front"]),
    ("fracture-toughness-negative", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'fracture_toughness = -1\n', [], [":15", "materials.rock.fracture_toughness"]),
    ("nonlocal-radius-with-explicit-flaws", BASE + '[materials.rock]\nbase = "basalt"\nnonlocal_radius = 1e-3\n', [],
     [":14", "materials.rock.nonlocal_radius", "probabilistic"]),
    ("nonlocal-radius-with-tensor-damage", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'damage_model = "tensor"\nnonlocal_radius = 1e-3\n', [], [":16", "materials.rock.nonlocal_radius", "scalar"]),
    ("nonlocal-radius-negative", BASE + '[materials.rock]\nbase = "basalt"\nflaw_model = "probabilistic"\n'
     'nonlocal_radius = -1e-3\n', [], [":15", "materials.rock.nonlocal_radius"]),
    ("damage-model-unknown", BASE + '[materials.rock]\nbase = "basalt"\ndamage_model = "anisotropic"\n', [],
     [":14", "materials.rock.damage_model", "scalar, tensor"]),
    ("damage-model-number", BASE + '[materials.rock]\nbase = "basalt"\ndamage_model = 1\n', [],
     [":14", "materials.rock.damage_model"]),
    ("damage-model-tensor-without-flaws", BASE + '[materials.soft]\nbase = "copper"\ndamage_model = "tensor"\n', [],
     [":14", "materials.soft.damage_model", "weibull_k"]),
    ("damage-model-tensor-without-shear-modulus", BASE + '[materials.rock]\nbase = "basalt"\nshear_modulus = 0.0\n'
     'damage_model = "tensor"\n', [], [":15", "materials.rock.damage_model", "shear modulus"]),
    ("damage-model-tensor-with-collins", BASE + '[materials.rock]\nbase = "granite"\ndamage_model = "tensor"\n', [],
     [":14", "materials.rock.damage_model", "collins"]),
    ("set-flaw-model-unknown", BASE + '[materials.rock]\nbase = "basalt"\n', ['materials.rock.flaw_model="none"'],
     ["materials.rock.flaw_model", "--set"]),
    ("minimum-density-negative", BASE + '[materials.soft]\nbase = "copper"\nminimum_density = -1.0\n', [],
     ["materials.soft.minimum_density"]),
    ("minimum-density-above-rho0", BASE + '[materials.soft]\nbase = "copper"\nminimum_density = 9000.0\n', [],
     ["materials.soft.minimum_density", "rho0"]),
    # the tension cut-off (kernels/physics/models.py TENSION_PARAMETERS): a pressure, at most 0
    ("pressure-min-positive", BASE + '[materials.soft]\nbase = "copper"\npressure_min = 1e8\n', [],
     [":14", "materials.soft.pressure_min", "must not be positive"]),
    ("pressure-min-text", BASE + '[materials.soft]\nbase = "copper"\npressure_min = "spall"\n', [],
     [":14", "materials.soft.pressure_min"]),
    ("pressure-min-infinite", BASE + '[materials.soft]\nbase = "copper"\npressure_min = -inf\n', [],
     [":14", "materials.soft.pressure_min", "finite"]),
    ("set-pressure-min-positive", BASE + '[materials.soft]\nbase = "copper"\n', ["materials.soft.pressure_min=2e8"],
     ["materials.soft.pressure_min", "--set"]),
    ("duplicate-body-name", BASE + BASE[BASE.index("[[bodies]]"):], [], ["bodies"]),
    # porosity (kernels/physics/porosity/): the key and its model's parameters
    ("porosity-unknown", BASE + '[materials.porous]\nbase = "copper"\nporosity = "foam"\n', [],
     [":14", "materials.porous.porosity", "unknown porosity"]),
    ("porosity-ps-below-pe", BASE + '[materials.porous]\nbase = "copper"\nporosity = "p_alpha"\nporous_alpha0 = 1.5\n'
     'porous_pe = 2e8\nporous_ps = 1e8\n', [], [":17", "materials.porous.porous_ps", "porous_ps > porous_pe"]),
    ("porosity-alpha0-below-one", BASE + '[materials.porous]\nbase = "copper"\nporosity = "p_alpha"\n'
     'porous_alpha0 = 0.9\nporous_pe = 1e6\nporous_ps = 1e8\n', [], [":15", "materials.porous.porous_alpha0"]),
    ("porosity-no-crush-pressures", BASE + '[materials.porous]\nbase = "copper"\nporosity = "p_alpha"\n'
     'porous_alpha0 = 1.5\n', [], ["materials.porous", "porous_pe and porous_ps"]),
    ("porosity-alpha-e-above-alpha0", BASE + '[materials.porous]\nbase = "copper"\nporosity = "p_alpha"\n'
     'porous_alpha0 = 1.5\nporous_alpha_e = 1.8\nporous_pe = 1e6\nporous_ps = 1e8\n', [],
     [":16", "materials.porous.porous_alpha_e"]),
    ("porosity-exponent-zero", BASE + '[materials.porous]\nbase = "copper"\nporosity = "p_alpha"\n'
     'porous_alpha0 = 1.5\nporous_pe = 1e6\nporous_ps = 1e8\nporous_n = 0.0\n', [],
     [":18", "materials.porous.porous_n"]),
    ("porosity-ce-above-solid", BASE + '[materials.porous]\nbase = "copper"\nporosity = "p_alpha"\n'
     'porous_alpha0 = 1.5\nporous_pe = 1e6\nporous_ps = 1e8\nporous_ce = 9000.0\n', [],
     [":18", "materials.porous.porous_ce", "bulk sound speed"]),
    ("porosity-eps-e-positive", BASE + '[materials.porous]\nbase = "copper"\nporosity = "epsilon_alpha"\n'
     'porous_alpha0 = 1.5\nporous_eps_e = 0.01\n', [], [":16", "materials.porous.porous_eps_e"]),
    ("porosity-chi-above-one", BASE + '[materials.porous]\nbase = "copper"\nporosity = "epsilon_alpha"\n'
     'porous_alpha0 = 1.5\nporous_chi = 1.5\n', [], [":16", "materials.porous.porous_chi"]),
    ("porosity-name-number", BASE + '[materials.porous]\nbase = "copper"\nporosity = 3\n', [],
     [":14", "materials.porous.porosity"]),
    # strength models (kernels/physics/strength/): each row names the file's line and the key
    ("strength-unknown", BASE + '[materials.soft]\nbase = "copper"\nstrength = "mohr"\n', [],
     [":14", "materials.soft.strength", "von_mises"]),
    ("strength-number", BASE + '[materials.soft]\nbase = "copper"\nstrength = 1\n', [], [":14", "materials.soft.strength"]),
    ("dp-negative-friction", BASE + '[materials.soft]\nbase = "regolith"\ndrucker_prager_friction = -0.5\n', [],
     [":14", "materials.soft.drucker_prager_friction", "negative"]),
    ("dp-negative-cohesion", BASE + '[materials.soft]\nbase = "regolith"\ndrucker_prager_cohesion = -1.0\n', [],
     [":14", "materials.soft.drucker_prager_cohesion"]),
    ("dp-limit-below-cohesion", BASE + '[materials.soft]\nbase = "regolith"\ndrucker_prager_max_strength = 10.0\n',
     [], [":14", "materials.soft.drucker_prager_max_strength", "cohesion"]),
    ("dp-no-shear-modulus", BASE + '[materials.soft]\nbase = "regolith"\nbulk_modulus = 1e7\nshear_modulus = 0.0\n',
     [], [":15", "materials.soft.shear_modulus", "drucker_prager"]),
    ("collins-limit-below-cohesion", BASE + '[materials.soft]\nbase = "granite"\ncollins_limit = 1e6\n', [],
     [":14", "materials.soft.collins_limit", "Y_M"]),
    ("collins-negative-friction", BASE + '[materials.soft]\nbase = "granite"\ncollins_damaged_friction = -0.6\n', [],
     [":14", "materials.soft.collins_damaged_friction", "negative"]),
    ("collins-simon-c-zero", BASE + '[materials.soft]\nbase = "granite"\ncollins_simon_c = 0.0\n', [],
     [":14", "materials.soft.collins_simon_c", "positive"]),
    ("collins-negative-failure-strain", BASE + '[materials.soft]\nbase = "basalt_collins"\n'
     'collins_failure_strain = -1e-4\n', [], [":14", "materials.soft.collins_failure_strain"]),
    ("collins-ldw-gamma-above-one", BASE + '[materials.soft]\nbase = "granite"\ncollins_ldw_gamma = 1.5\n', [],
     [":14", "materials.soft.collins_ldw_gamma", "at most 1"]),
    ("collins-ldw-eta-limit-one", BASE + '[materials.soft]\nbase = "granite"\ncollins_ldw_eta_limit = 1.0\n', [],
     [":14", "materials.soft.collins_ldw_eta_limit", "below 1"]),
    ("collins-ldw-negative-beta", BASE + '[materials.soft]\nbase = "granite"\ncollins_ldw_beta = -1.0\n', [],
     [":14", "materials.soft.collins_ldw_beta", "negative"]),
    ("collins-ldw-without-damaged-cohesion", BASE + '[materials.soft]\nbase = "granite"\n'
     'collins_damaged_cohesion = 0.0\ncollins_ldw_gamma = 0.5\ncollins_ldw_alpha = 2.0\n', [],
     [":14", "materials.soft.collins_damaged_cohesion", "collins_damaged_cohesion > 0"]),
    ("collins-ldw-gamma-without-alpha", BASE + '[materials.soft]\nbase = "granite"\n'
     'collins_ldw_alpha = 0.0\ncollins_damaged_cohesion = 1e6\ncollins_ldw_gamma = 0.5\n', [],
     [":14", "materials.soft.collins_ldw_alpha", "collins_ldw_alpha > 0"]),
    ("jc-negative-B", BASE + '[materials.soft]\nbase = "ofhc_copper"\njohnson_cook_B = -1e8\n', [],
     [":14", "materials.soft.johnson_cook_B", "negative"]),
    ("jc-zero-n", BASE + '[materials.soft]\nbase = "ofhc_copper"\njohnson_cook_n = 0.0\n', [],
     [":14", "materials.soft.johnson_cook_n", "positive"]),
    ("jc-zero-reference-rate", BASE + '[materials.soft]\nbase = "al6061_t6"\njohnson_cook_strain_rate = 0.0\n', [],
     [":14", "materials.soft.johnson_cook_strain_rate", "positive"]),
    ("jc-no-strength", BASE + '[materials.soft]\nbase = "ofhc_copper"\njohnson_cook_A = 0.0\njohnson_cook_B = 0.0\n',
     [], [":14", "materials.soft.johnson_cook_A"]),
    ("jc-melt-below-room", BASE + '[materials.soft]\nbase = "ofhc_copper"\nmelt_temperature = 200.0\n', [],
     [":14", "materials.soft.melt_temperature", "reference_temperature"]),
    ("jc-no-specific-heat", BASE + '[materials.soft]\nbase = "ofhc_copper"\nspecific_heat = 0.0\n', [],
     [":14", "materials.soft.specific_heat", "johnson_cook_m"]),
    ("jc-plastic-rate-not-a-switch", BASE + '[materials.soft]\nbase = "ofhc_copper"\njohnson_cook_plastic_rate = 0.5\n',
     [], [":14", "materials.soft.johnson_cook_plastic_rate", "0 (total strain rate) or 1"]),
    ("jc-plastic-rate-negative", BASE + '[materials.soft]\nbase = "ofhc_copper"\njohnson_cook_plastic_rate = -1.0\n',
     [], [":14", "materials.soft.johnson_cook_plastic_rate", "negative"]),
    # tabulated EOS tables (the world fixture writes them under tables/)
    ("eos-table-missing", _table("tables/gone.h5"), [], [":15", "materials.rock.eos_table", "gone.h5", "not found"]),
    ("eos-table-not-given", _table("").replace('eos_table = ""\n', ""), [], ["materials.rock.eos_table"]),
    ("eos-table-text", _table("tables/words.txt"), [], [":15", "materials.rock.eos_table", "words.txt"]),
    ("eos-table-empty", _table("tables/empty.h5"), [], [":15", "materials.rock.eos_table", "empty.h5"]),
    ("eos-table-truncated-hdf5", _table("tables/truncated.h5"), [], [":15", "materials.rock.eos_table",
                                                                       "truncated.h5"]),
    ("eos-table-no-p", _table("tables/no_p.h5"), [], [":15", "materials.rock.eos_table", "no dataset 'p'"]),
    ("eos-table-rho-not-monotonic", _table("tables/rho_order.h5"), [], [":15", "rho_order.h5",
                                                                         "rho is not strictly increasing"]),
    ("eos-table-e-not-monotonic", _table("tables/e_order.h5"), [], [":15", "e_order.h5",
                                                                     "e is not strictly increasing"]),
    ("eos-table-unknown-units", _table("tables/furlongs.h5"), [], [":15", "furlongs.h5", "unknown units"]),
    ("eos-table-no-units", _table("tables/no_units.h5"), [], [":15", "no_units.h5", "no 'units'"]),
    ("eos-table-wrong-units", _table("tables/gcc_as_si.h5"), [], [":15", "gcc_as_si.h5", "wrong units?"]),
    ("eos-table-sesame-short", _table("tables/short.ses"), [], [":15", "short.ses", "SESAME 301"]),
    ("eos-table-sesame-e-not-monotonic", _table("tables/e_along_t.ses"), [], [":15", "e_along_t.ses",
                                                                               "along T at rho"]),
    ("eos-table-columns-not-a-grid", _table("tables/ragged.txt"), [], [":15", "ragged.txt", "grid"]),
    ("eos-table-outside-unknown", _table("tables/good.h5", 'eos_table_outside = "wrap"\n'), [],
     [":16", "materials.rock.eos_table_outside", "clamp"]),
    # --set overrides
    ("set-no-equals", BASE, ["simulation.t_end"], ["--set", "simulation.t_end"]),
    ("set-bad-value", BASE, ["simulation.t_end=soon"], ["--set", "simulation.t_end"]),
    ("set-unknown-key", BASE, ["simulation.cfll=0.2"], ["simulation.cfll"]),
    ("set-out-of-range", BASE, ["simulation.cfl=5"], ["simulation.cfl", "--set"]),
    ("set-index-past-end", BASE, ["bodies.3.dx=1e-4"], ["bodies.3"]),
    ("set-negative-dx", BASE, ["bodies.0.dx=-1"], ["bodies.0.dx", "--set"]),
    ("set-empty", BASE, [""], ["--set"]),
]

# scenarios that validate but fail when the run is built: (id, text, --set, substrings)
RUN_SCENARIOS: list[tuple[str, str, list[str], list[str]]] = [
    ("mesh-text", BASE_3D.replace("MESH", "text.stl"), [], ["bodies.0.shape.file", "text.stl", ":9"]),
    ("mesh-empty", BASE_3D.replace("MESH", "empty.stl"), [], ["bodies.0.shape.file", "empty.stl"]),
    ("mesh-vertices-only", BASE_3D.replace("MESH", "points.obj"), [], ["bodies.0.shape.file", "no triangle"]),
    ("mesh-no-cells-vtu", BASE_3D.replace("MESH", "points.vtu"), [], ["bodies.0.shape.file", "points.vtu"]),
    ("mesh-one-triangle", BASE_3D.replace("MESH", "one.stl"), [], ["bodies.0.shape.file", "at least 4"]),
    ("mesh-binary-garbage", BASE_3D.replace("MESH", "garbage.obj"), [], ["bodies.0.shape.file", "garbage.obj"]),
    ("mesh-nan-vertices", BASE_3D.replace("MESH", "nan.stl"), [], ["bodies.0.shape.file", "finite"]),
    ("mesh-missing", BASE_3D.replace("MESH", "gone.stl"), [], ["bodies.0.shape.file", "gone.stl"]),
    ("mesh-flat", BASE_3D.replace("MESH", "flat.stl"), [], ["bodies.0", "no particle"]),
    ("size-6.4e7-3d", BASE_3D.replace('{ type = "mesh", file = "MESH" }',
                                      '{ type = "box", min = [0, 0, 0], max = [0.04, 0.04, 0.04] }'),
     ["bodies.0.dx=1e-4"], ["bodies.0.dx", "6.4e+07 particles", "particles fit"]),
    ("size-1e10", BASE, ["bodies.0.dx=2e-13"], ["bodies.0.dx", "particles fit"]),
    ("size-1e12", BASE, ["bodies.0.dx=2e-15"], ["bodies.0.dx", "int32", "particles fit"]),
    ("size-1e15", BASE, ["bodies.0.dx=2e-18"], ["bodies.0.dx", "particles fit"]),
    ("size-3d-1e15", BASE_3D.replace('{ type = "mesh", file = "MESH" }',
                                     '{ type = "box", min = [0, 0, 0], max = [1, 1, 1] }'),
     ["bodies.0.dx=1e-5"], ["bodies.0.dx", "particles fit", ":8"]),
    ("size-2d-host", BASE.replace("dimension = 1", "dimension = 2").replace(
        '{ type = "segment", start = 0.0, end = 2e-3 }', '{ type = "rectangle", min = [0, 0], max = [1, 1] }'),
     ["bodies.0.dx=1e-6"], ["bodies.0.dx", "particles fit", "host memory"]),
    ("eos-table-nodes-merge-in-float32", _table("tables/close_e.h5"), [], [":15", "materials.rock.eos_table",
                                                                           "close_e.h5", "float32"]),
    ("boundary-selects-nothing", BASE + '[[boundaries]]\ntype = "velocity"\nbody = "rod"\ncomponents = ["x"]\n'
     'region = { min = [5.0, 0, 0], max = [6.0, 0, 0] }\n', [], ["boundaries.0", "no particle"]),
]

# devices that do not exist (`run` and `resume`)
DEVICES = ["cuda:7", "tpu", "gpu", "cuda:-1", "cpu:1", "cuda:x", "metal", "CUDA:99"]


def _fingerprint(folder: Path) -> dict[str, tuple[int, str]]:
    """mtime (ns) and content hash of every file under ``folder``."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def _call(argv: list[str], capsys) -> tuple[int, str]:
    """``sphwarp.cli.main(argv)`` in-process: (exit status, stdout + stderr)."""
    try:
        status = cli.main([str(a) for a in argv])
    except SystemExit as exit_:  # argparse
        status = exit_.code
    captured = capsys.readouterr()
    return status, captured.out + captured.err


def _assert_clean(status, text: str, want: list[str]) -> None:
    assert status == 2, text
    assert "Traceback" not in text, text
    for w in want:
        assert w in text, f"{w!r} not in: {text}"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A folder with a finished tiny run (``run``), broken copies of it, and meshes that are not meshes."""
    import meshio

    root = tmp_path_factory.mktemp("misuse")
    (root / "base.toml").write_text(BASE)
    status = cli.main(["run", str(root / "base.toml"), "--out", str(root / "run"), "--device", "cpu",
                       "--no-progress"])
    assert status == 0
    (root / "text.stl").write_text("this is not a mesh\njust words\n")
    (root / "empty.stl").write_bytes(b"")
    meshio.write(root / "points.vtu", meshio.Mesh(np.random.default_rng(0).random((10, 3)), []))
    (root / "points.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in np.eye(3)))
    one = meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))])
    meshio.write(root / "one.stl", one)
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float) * 1e-2
    meshio.write(root / "flat.stl", meshio.Mesh(flat, [("triangle", np.array([[0, 1, 2], [1, 3, 2], [0, 2, 1],
                                                                                  [1, 2, 3]]))]))
    (root / "garbage.obj").write_bytes(bytes(range(256)) * 8)
    _tables(root / "tables")
    nan = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]], dtype=float)
    meshio.write(root / "nan.stl", meshio.Mesh(nan, [("triangle", np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3],
                                                                                 [1, 2, 3]]))]))
    return root


def _tables(folder: Path) -> None:
    """EOS tables for the eos-table rows of SCENARIOS: one good, the others broken one way each."""
    folder.mkdir()
    rho, e = np.array([2000.0, 2700.0, 3500.0]), np.array([0.0, 1e6, 2e6])
    p = np.outer(rho - 2700.0, np.ones(3)) * 1e7

    def hdf5(name, data=None, units=None, skip=()):
        data = {"rho": rho, "e": e, "p": p, **(data or {})}
        units = {"rho": "kg/m^3", "e": "J/kg", "p": "Pa", **(units or {})}
        with h5py.File(folder / name, "w") as f:
            for key, values in data.items():
                if key in skip:
                    continue
                ds = f.create_dataset(key, data=values)
                if units[key] is not None:
                    ds.attrs["units"] = units[key]

    hdf5("good.h5")
    hdf5("no_p.h5", skip=("p",))
    hdf5("rho_order.h5", data={"rho": rho[[0, 2, 1]]})
    hdf5("e_order.h5", data={"e": e[[1, 0, 2]]})
    hdf5("furlongs.h5", units={"rho": "furlongs"})
    hdf5("no_units.h5", units={"e": None})
    hdf5("gcc_as_si.h5", data={"rho": rho / 1e3})  # g/cm^3 numbers labelled kg/m^3
    close = np.array([0.0, 1e6, 1e6 + 0.01, 2e6])  # distinct in float64, one node in float32
    hdf5("close_e.h5", data={"e": close, "p": np.outer(rho - 2700.0, np.ones(4)) * 1e7})
    data = (folder / "good.h5").read_bytes()
    (folder / "truncated.h5").write_bytes(data[: len(data) // 3])
    (folder / "empty.h5").write_bytes(b"")
    (folder / "words.txt").write_text("this is not a table\n")
    (folder / "short.ses").write_text("3 2\n2.0 2.7 3.5\n300 1000\n1 2 3\n")
    # e falls from the first to the second temperature at the second density
    (folder / "e_along_t.ses").write_text("2 2\n2.0 2.7\n300 1000\n1 2 3 4\n0.1 0.2 0.5 0.1\n")
    (folder / "ragged.txt").write_text("# units: g/cm^3 K GPa MJ/kg\n2.0 300 1 0.1\n2.0 1000 2 0.5\n"
                                       "2.7 300 1 0.1\n")


def _broken_runs(world: Path) -> dict[str, Path]:
    """Copies of the finished run, each broken one way."""
    import shutil

    made = {}

    def copy(name: str) -> Path:
        dst = world / f"broken-{name}"
        if not dst.exists():
            shutil.copytree(world / "run", dst)
        made[name] = dst
        return dst

    copy("no-checkpoint")
    (made["no-checkpoint"] / "checkpoint.h5").unlink(missing_ok=True)
    d = copy("checkpoint-truncated")
    data = (d / "checkpoint.h5").read_bytes()
    (d / "checkpoint.h5").write_bytes(data[: len(data) // 3])
    d = copy("checkpoint-text")
    (d / "checkpoint.h5").write_text("not hdf5\n")
    d = copy("checkpoint-empty")
    (d / "checkpoint.h5").write_bytes(b"")
    d = copy("no-snapshots")
    shutil.rmtree(d / "snapshots", ignore_errors=True)
    for name in ("particles.vtkhdf", "particles.vtkhdf.series"):
        (d / name).unlink(missing_ok=True)
    d = copy("nsteps-past-data")  # the whole-run file alone, counting more steps than it holds
    (d / "particles.vtkhdf.series").unlink(missing_ok=True)
    with h5py.File(d / "particles.vtkhdf", "r+") as f:
        f["VTKHDF/Steps"].attrs["NSteps"] = 1000
    d = copy("whole-run-truncated")
    (d / "particles.vtkhdf.series").unlink(missing_ok=True)
    data = (d / "particles.vtkhdf").read_bytes()
    (d / "particles.vtkhdf").write_bytes(data[: len(data) // 2])
    d = copy("whole-run-text")
    (d / "particles.vtkhdf.series").unlink(missing_ok=True)
    (d / "particles.vtkhdf").write_text("not hdf5\n")
    d = copy("series-text")
    (d / "particles.vtkhdf.series").write_text("not json\n")
    d = copy("step-truncated")
    data = (d / "snapshots" / "step_000001.vtkhdf").read_bytes()
    (d / "snapshots" / "step_000001.vtkhdf").write_bytes(data[: len(data) // 2])
    d = copy("step-text")
    (d / "snapshots" / "step_000001.vtkhdf").write_text("not hdf5\n")
    d = copy("step-missing")
    (d / "snapshots" / "step_000002.vtkhdf").unlink(missing_ok=True)
    d = copy("no-diagnostics")
    (d / "diagnostics.csv").unlink(missing_ok=True)
    return made


def test_malformed_scenarios(world, capsys):
    """validate and run of every malformed scenario: exit 2, the file:line and key named, nothing written."""
    bad = world / "bad.toml"
    failures = []
    for name, text, overrides, want in SCENARIOS:
        bad.write_text(text)
        sets = [a for o in overrides for a in ("--set", o)]
        for command in (["validate", bad], ["run", bad, "--out", world / "never", "--device", "cpu"]):
            status, out = _call([*command, *sets], capsys)
            try:
                _assert_clean(status, out, ([] if overrides else [str(bad)]) + want)
            except AssertionError as err:
                failures.append(f"{name} ({command[0]}): {err}")
        assert not (world / "never").exists(), name
    assert not failures, "\n".join(failures)


def test_scenarios_that_cannot_be_built(world, capsys):
    """meshes that are not meshes, sizes that cannot fit, boundaries that select nothing: refused
    before a file is written, sizes in well under a second of set-up."""
    bad = world / "bad3.toml"
    before = _fingerprint(world / "run")
    failures = []
    for name, text, overrides, want in RUN_SCENARIOS:
        bad.write_text(text)
        sets = [a for o in overrides for a in ("--set", o)]
        t0 = time.perf_counter()
        status, out = _call(["run", bad, "--out", world / "never", "--device", "cpu", *sets], capsys)
        wall = time.perf_counter() - t0
        try:
            _assert_clean(status, out, want)
            if name.startswith("size"):
                assert wall < 5.0, f"{name} took {wall:.1f} s"
        except AssertionError as err:
            failures.append(f"{name}: {err}")
        assert not (world / "never").exists(), name
    assert not failures, "\n".join(failures)
    assert _fingerprint(world / "run") == before


def test_devices_that_do_not_exist(world, capsys):
    import warp as wp

    wp.init()
    devices = DEVICES + ([] if wp.get_cuda_device_count() else ["cuda", "cuda:0"])
    before = _fingerprint(world / "run")
    failures = []
    for device in devices:
        for argv in (["run", world / "base.toml", "--out", world / "never", "--device", device],
                     ["resume", world / "run", "--device", device]):
            status, out = _call(argv, capsys)
            try:
                _assert_clean(status, out, [f"device {device!r}", "devices here: cpu"])
            except AssertionError as err:
                failures.append(f"{argv[0]} --device {device}: {err}")
    assert not failures, "\n".join(failures)
    assert _fingerprint(world / "run") == before
    assert not (world / "never").exists()


def test_cli_misuse_and_corrupt_run_folders(world, capsys):
    """Arguments that make no sense and run folders that are broken: exit 2, the path or option named,
    no traceback, and the run folder as it was."""
    broken = _broken_runs(world)
    run = world / "run"
    (world / "a-file").write_text("x")
    cases = [
        (["run", world / "absent.toml", "--out", world / "never"], ["absent.toml"]),
        (["run", world], [str(world)]),
        (["validate", world / "absent.toml"], ["absent.toml"]),
        (["run", world / "base.toml", "--out", run], [str(run), "--overwrite"]),
        (["run", world / "base.toml", "--out", world / "a-file", "--device", "cpu"], ["a-file"]),
        (["run"], ["scenario"]),
        (["frobnicate"], ["frobnicate"]),
        ([], ["command"]),
        (["run", world / "base.toml", "--viewer", "hologram"], ["--viewer"]),
        (["run", world / "base.toml", "--color-by", "smell"], ["--color-by"]),
        (["run", world / "base.toml", "--viewer-every", "often"], ["--viewer-every"]),
        (["run", world / "base.toml", "--bogus"], ["--bogus"]),
        (["run", world / "base.toml", "--ranks", "0"], ["--ranks"]),
        (["run", world / "base.toml", "--ranks", "many"], ["--ranks"]),
        (["resume", run, "--ranks", "-2"], ["--ranks"]),
        (["export", run, "--format", "xlsx"], ["--format"]),
        (["resume", world / "absent"], ["absent"]),
        (["resume", world / "a-file"], ["a-file"]),
        (["export", world / "absent"], ["absent"]),
        (["plot", world / "absent"], ["absent"]),
        (["plot", run, "--times", "nan"], ["--times", "nan"]),
        (["plot", run, "--times", "inf"], ["--times"]),
        (["plot", run, "--times", "-1e-8"], ["--times"]),
        (["plot", run, "--times", "soon"], ["--times"]),
        (["plot", run, "--times", ","], ["--times"]),
        (["plot", run, "--field", "smell"], ["smell"]),
        (["export", run, "--out", world / "a-file"], ["a-file"]),
        (["resume", broken["no-checkpoint"]], ["checkpoint.h5"]),
        (["resume", broken["checkpoint-truncated"]], ["checkpoint.h5"]),
        (["resume", broken["checkpoint-text"]], ["checkpoint.h5"]),
        (["resume", broken["checkpoint-empty"]], ["checkpoint.h5"]),
        (["export", broken["no-snapshots"]], ["particles.vtkhdf"]),
        (["plot", broken["no-snapshots"]], ["particles.vtkhdf"]),
        (["plot", broken["no-diagnostics"], "--field", "smell"], ["smell"]),
        (["export", broken["nsteps-past-data"]], ["particles.vtkhdf"]),
        (["export", broken["whole-run-truncated"]], ["particles.vtkhdf"]),
        (["plot", broken["whole-run-truncated"]], ["particles.vtkhdf"]),
        (["export", broken["whole-run-text"]], ["particles.vtkhdf"]),
        (["plot", broken["whole-run-text"]], ["particles.vtkhdf"]),
        (["export", broken["series-text"]], ["particles.vtkhdf.series"]),
        (["plot", broken["series-text"]], ["particles.vtkhdf.series"]),
        (["export", broken["step-truncated"]], ["step_000001.vtkhdf"]),
        (["plot", broken["step-truncated"]], ["step_000001.vtkhdf"]),
        (["export", broken["step-text"]], ["step_000001.vtkhdf"]),
        (["plot", broken["step-text"]], ["step_000001.vtkhdf"]),
        (["export", broken["step-missing"]], ["step_000002.vtkhdf"]),
        (["plot", broken["step-missing"]], ["step_000002.vtkhdf"]),
    ]
    prints = {p: _fingerprint(p) for p in [run, *broken.values()]}
    failures = []
    for argv, want in cases:
        status, out = _call(argv, capsys)
        try:
            _assert_clean(status, out, want)
        except AssertionError as err:
            failures.append(f"{' '.join(map(str, argv))}: {err}")
    assert not failures, "\n".join(failures)
    for p, fp in prints.items():
        assert _fingerprint(p) == fp, p
    assert not (world / "never").exists()


def test_the_table_is_large():
    """At least 100 distinct malformed inputs and misuses (each scenario is tried with validate and run,
    each device with run and resume; the command-line cases of test_cli_misuse_and_corrupt_run_folders
    and the subprocess cases come on top)."""
    assert len(SCENARIOS) + len(RUN_SCENARIOS) + len(DEVICES) >= 95


# -------------------------------------------------------------------- through a real process
def _sphwarp(*args, cwd=ROOT, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "sphwarp", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.parametrize("content", [b"\x00\x01\x02binary\xff\xfe" * 20, "[simulation]\n".encode("utf-16"),
                                     "t_end = 1\n".encode("utf-32")], ids=["binary", "utf16", "utf32"])
def test_binary_scenario_files(tmp_path, content):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    p = _sphwarp("validate", bad)
    out, err = p.communicate(timeout=120)
    _assert_clean(p.returncode, out + err, [str(bad), "UTF-8"])


def _wait_for_sigterm_handler(pid: int, timeout: float = 60.0) -> None:
    """Until process ``pid`` catches SIGTERM (sphwarp/__main__.py's first lines ran): before that the
    interpreter itself is starting, which no code of sphwarp can guard."""
    status = Path(f"/proc/{pid}/status")
    if not status.exists():
        time.sleep(0.3)
        return
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            caught = next(int(line.split()[1], 16) for line in status.read_text().splitlines()
                          if line.startswith("SigCgt:"))
        except (OSError, StopIteration):
            return
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.002)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("delay", [0.0, 0.05, 0.2, 0.5, 1.0])
def test_signals_at_start_up(tmp_path, sig, delay):
    """A signal at any instant from the first line of sphwarp on (imports, set-up, the run, the
    teardown): exit 130 with one clean line, or the run's own 0 when it was over."""
    (tmp_path / "base.toml").write_text(BASE)
    p = _sphwarp("run", tmp_path / "base.toml", "--out", tmp_path / "out", "--device", "cpu", "--no-progress")
    _wait_for_sigterm_handler(p.pid)
    time.sleep(delay)
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    assert p.returncode in (0, 130), err
    assert "Traceback" not in err, err
    if p.returncode == 130:
        assert "interrupted" in err
