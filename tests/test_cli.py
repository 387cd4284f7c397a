"""The command line as a user meets it: exit codes, messages, the output folder."""

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from sphwarp.output.diagnostics import read_diagnostics
from sphwarp.output.vtkhdf import read_vtkhdf

ROOT = Path(__file__).resolve().parents[1]


def sphwarp(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "sphwarp", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_run_writes_the_output_folder(tmp_path):
    out = tmp_path / "run"
    r = sphwarp("run", "scenarios/planar_impact.toml", "--out", str(out), "--device", "cpu",
                "--set", "simulation.t_end=2e-7", "--set", "simulation.output_interval=1e-7")
    assert r.returncode == 0, r.stderr
    assert "600 particles" in r.stderr
    assert {p.name for p in out.iterdir()} >= {"scenario.toml", "particles.vtkhdf", "diagnostics.csv"}
    steps = read_vtkhdf(out / "particles.vtkhdf")
    assert [s["time"] for s in steps] == [0.0, 1e-7, 2e-7]
    names = {"density", "pressure", "velocity", "internal_energy", "sound_speed", "smoothing_length", "mass",
             "material_id", "body_id", "deviatoric_stress", "damage"}
    assert names <= set(steps[-1]["point_data"])
    assert steps[-1]["points"].shape == (600, 3)
    with h5py.File(out / "particles.vtkhdf") as f:
        assert f["VTKHDF"].attrs["Type"] in (b"PolyData", "PolyData")
    d = read_diagnostics(out / "diagnostics.csv")
    assert d["time"][0] == 0.0 and d["time"][-1] == 2e-7
    assert np.all(np.diff(d["step"]) > 0)
    # the resolved scenario reproduces the run's settings
    r = sphwarp("validate", str(out / "scenario.toml"))
    assert r.returncode == 0 and "t_end = 2e-07" in r.stdout
    # an existing run is not overwritten
    r = sphwarp("run", "scenarios/planar_impact.toml", "--out", str(out), "--device", "cpu")
    assert r.returncode == 2 and "--overwrite" in r.stderr
    assert len(read_vtkhdf(out / "particles.vtkhdf")) == 3


def test_bad_input_is_one_clear_message_with_file_line_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[simulation]\ndimension = 1\nt_end = 1e-6\n\n[[bodies]]\nmaterial = "basalt"\n'
                   'dx = 1e-4\nshape = { type = "segment", start = 0.0, end = 1e-2 }\ndensity = -2700.0\n')
    r = sphwarp("run", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert f"{bad}:9: bodies.0.density" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()
    bad.write_text("[simulation\ndimension = 1\n")
    r = sphwarp("validate", str(bad))
    assert r.returncode == 2 and f"{bad}:1" in r.stderr and "Traceback" not in r.stderr
    r = sphwarp("validate", "scenarios/planar_impact.toml", "--set", "simulation.cfll=0.2")
    assert r.returncode == 2 and "cfll" in r.stderr and "did you mean 'cfl'" in r.stderr
    r = sphwarp("validate", str(tmp_path / "missing.toml"))
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_info_lists_versions_and_devices():
    r = sphwarp("info")
    assert r.returncode == 0
    assert "warp 1." in r.stdout and "device cpu" in r.stdout
