"""The output folder of a run.

    OUT/scenario.toml      the resolved scenario (every default filled in)
    OUT/particles.vtkhdf   VTKHDF transient PolyData, one step per output time (ParaView)
    OUT/diagnostics.csv    time, step, dt, energies, momentum, max damage

An existing folder with run output is never overwritten unless ``overwrite=True``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sphwarp.output.diagnostics import DIAGNOSTIC_COLUMNS, DiagnosticsCSV
from sphwarp.output.vtkhdf import VTKHDFWriter

RUN_FILES = ("scenario.toml", "particles.vtkhdf", "diagnostics.csv")


class OutputFolderError(RuntimeError):
    pass


class OutputFolder:
    def __init__(self, path: Path, snapshots: VTKHDFWriter, diagnostics: DiagnosticsCSV):
        self.path = path
        self.snapshots = snapshots
        self.diagnostics = diagnostics

    @classmethod
    def create(cls, path, scenario, overwrite: bool = False) -> "OutputFolder":
        path = Path(path)
        if check_output_folder(path, overwrite):
            for f in RUN_FILES:
                if (path / f).exists():
                    os.remove(path / f)
        try:
            path.mkdir(parents=True, exist_ok=True)
            tmp = path / "scenario.toml.tmp"
            tmp.write_text(scenario.to_toml())
            os.replace(tmp, path / "scenario.toml")
            snapshots = VTKHDFWriter(path / "particles.vtkhdf")
            diagnostics = DiagnosticsCSV(path / "diagnostics.csv", DIAGNOSTIC_COLUMNS)
        except OSError as err:
            raise OutputFolderError(f"cannot write the output folder {path}: {err.strerror or err}") from err
        return cls(path, snapshots, diagnostics)

    def write_snapshot(self, time: float, positions: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        try:
            self.snapshots.append(time, positions, fields)
        except OSError as err:
            raise OutputFolderError(f"cannot write a snapshot to {self.snapshots.path}: {err}") from err

    def write_diagnostics(self, row: dict) -> None:
        try:
            self.diagnostics.append(row)
        except OSError as err:
            raise OutputFolderError(f"cannot write {self.diagnostics.path}: {err}") from err

    def close(self) -> None:
        self.snapshots.close()
        self.diagnostics.close()


def check_output_folder(path, overwrite: bool) -> bool:
    """True when ``path`` holds an earlier run (which ``overwrite`` allows replacing)."""
    path = Path(path)
    held = path.exists() and any((path / f).exists() for f in RUN_FILES)
    if held and not overwrite:
        raise OutputFolderError(f"output folder {path} already holds a run; pass --overwrite to replace it "
                                "or choose another --out")
    if path.exists() and not path.is_dir():
        raise OutputFolderError(f"output path {path} exists and is not a folder")
    return held
