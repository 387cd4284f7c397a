"""Transient VTKHDF PolyData snapshots of point particles (ParaView/VTK read them natively).

One file holds the whole run: one *step* per output time, one *part* per step, one vertex cell
per particle, and the particle count may change from step to step. Everything is appended to
resizable, chunked datasets (gzip level 1 + shuffle when ``compression=True``); a step is
located through the offsets in ``/VTKHDF/Steps`` (VTKHDF spec, "Transient data")::

    /VTKHDF                        attrs Version = [2, 3] (int64), Type = "PolyData" (fixed ASCII)
      NumberOfPoints       (S,)      int64  points of each step (= of its single part)
      Points               (P, 3)    float  all steps' points, one after the other (P = sum n_k)
      Vertices/                             one vertex cell per point, ids local to the part:
        NumberOfCells      (S,)      int64  n_k
        NumberOfConnectivityIds (S,) int64  n_k
        Offsets            (P + S,)  int64  0..n_k for each step (NumberOfCells + 1 per part)
        Connectivity       (P,)      int64  0..n_k-1 for each step
      Lines/, Polygons/, Strips/            same four datasets, empty: counts 0, Offsets one 0 per
                                            step, Connectivity empty (PolyData needs all four)
      PointData/<name>     (P,) | (P, c) one array per field; an (n, 3, 3) tensor is stored
                                            row-major as (n, 9); attr ``sphwarp_shape`` keeps
                                            the per-point shape given by the caller
      CellData/, FieldData/                 empty
      Steps/                        attr NSteps (int64): number of COMPLETE steps
        Values             (S,)      float64 time of each step [s]
        PartOffsets        (S,)      int64  k (first part of step k)
        NumberOfParts      (S,)      int64  1
        PointOffsets       (S,)      int64  first row of step k in Points
        CellOffsets        (S, 4)    int64  cells before step k per topology
                                            (Vertices, Lines, Polygons, Strips)
        ConnectivityIdOffsets (S, 4) int64  connectivity ids before step k per topology
        PointDataOffsets/<name> (S,) int64  first row of step k in PointData/<name>
        CellDataOffsets/, FieldDataOffsets/ empty

Crash safety: ``append`` grows and fills every dataset, then writes ``Steps/NSteps`` last and
flushes. Readers (VTK's and :func:`read_vtkhdf`) trust ``NSteps`` and the offsets, so rows left
by a process killed inside ``append`` are ignored; :meth:`VTKHDFWriter.open_append` cuts them off
before appending again. The file is created with ``libver=("earliest", "v110")`` so that older
HDF5/ParaView builds read it and no file-consistency flag is left behind by a killed writer.
Booleans are stored as uint8 (VTK has no HDF5 bool type).
"""

from __future__ import annotations

import os

import h5py
import numpy as np

__all__ = ["VTKHDFWriter", "read_vtkhdf"]

TOPOLOGIES = ("Vertices", "Lines", "Polygons", "Strips")
_LIBVER = ("earliest", "v110")
_VERSION = np.array([2, 3], dtype=np.int64)
_CHUNK_BYTES = 1 << 18  # target size of one chunk of a per-point dataset
_STEP_CHUNK = 256  # rows per chunk of per-step datasets


def _stored_dtype(dtype) -> np.dtype:
    dtype = np.dtype(dtype)
    return np.dtype(np.uint8) if dtype == np.bool_ else dtype


def _stored_tail(shape) -> tuple[int, ...]:
    """Per-point shape in the file: () for scalars, (c,) otherwise (tensors flattened)."""
    shape = tuple(int(s) for s in shape)
    return () if not shape else (int(np.prod(shape)),)


class VTKHDFWriter:
    """Appends particle snapshots to a transient VTKHDF PolyData file (layout: module docstring).

    ``fields`` maps a point-data name to ``(shape_tail, dtype)``, e.g. ``{"density": ((),
    np.float32), "velocity": ((3,), np.float32), "deviatoric_stress": ((3, 3), np.float32)}``.
    Fields may also be introduced by the first :meth:`append` (shape and dtype from the arrays);
    after the first step the set of names is fixed.
    """

    def __init__(self, path, fields: dict | None = None, compression: bool = True):
        self.path = os.fspath(path)
        self._compression = bool(compression)
        self._file = h5py.File(self.path, "w", libver=_LIBVER)
        try:
            root = self._file.create_group("VTKHDF")
            root.attrs["Version"] = _VERSION
            root.attrs["Type"] = np.bytes_("PolyData")
            self._new_steps(root, "NumberOfPoints", ())
            for topo in TOPOLOGIES:
                g = root.create_group(topo)
                self._new_steps(g, "NumberOfCells", ())
                self._new_steps(g, "NumberOfConnectivityIds", ())
                self._new_points(g, "Offsets", (), np.int64)
                self._new_points(g, "Connectivity", (), np.int64)
            for name in ("PointData", "CellData", "FieldData"):
                root.create_group(name)
            steps = root.create_group("Steps")
            steps.attrs["NSteps"] = np.int64(0)
            self._new_steps(steps, "Values", (), np.float64)
            for name in ("PartOffsets", "NumberOfParts", "PointOffsets"):
                self._new_steps(steps, name, ())
            self._new_steps(steps, "CellOffsets", (4,))
            self._new_steps(steps, "ConnectivityIdOffsets", (4,))
            for name in ("PointDataOffsets", "CellDataOffsets", "FieldDataOffsets"):
                steps.create_group(name)
            self._fields: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
            for name, (shape, dtype) in (fields or {}).items():
                self._add_field(name, tuple(shape), dtype)
            self._file.flush()
        except BaseException:
            self._file.close()
            raise

    # ------------------------------------------------------------------ dataset helpers
    def _new_steps(self, group, name, tail, dtype=np.int64):
        group.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype,
                             chunks=(_STEP_CHUNK, *tail))

    def _new_points(self, group, name, tail, dtype):
        dtype = np.dtype(dtype)
        rows = max(1024, _CHUNK_BYTES // (dtype.itemsize * int(np.prod(tail, dtype=np.int64))))
        opts = dict(compression="gzip", compression_opts=1, shuffle=True) if self._compression else {}
        return group.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype,
                                    chunks=(rows, *tail), **opts)

    def _add_field(self, name, shape, dtype):
        if "/" in name or not name:
            raise ValueError(f"invalid point-data name {name!r}")
        dtype = _stored_dtype(dtype)
        ds = self._new_points(self._root["PointData"], name, _stored_tail(shape), dtype)
        ds.attrs["sphwarp_shape"] = np.array(shape, dtype=np.int64)
        self._new_steps(self._root["Steps/PointDataOffsets"], name, ())
        self._fields[name] = (shape, dtype)

    @property
    def _root(self):
        return self._file["VTKHDF"]

    @property
    def nsteps(self) -> int:
        """Number of complete steps in the file."""
        return int(self._root["Steps"].attrs["NSteps"])

    @property
    def times(self) -> np.ndarray:
        return self._root["Steps/Values"][: self.nsteps]

    @property
    def fields(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        return dict(self._fields)

    # ------------------------------------------------------------------ writing
    def append(self, time: float, points, point_data: dict | None = None) -> None:
        """Append one step: ``points`` (n, 3) [m] at ``time`` [s] and per-point ``point_data``."""
        point_data = point_data or {}
        points = np.asarray(points)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (n, 3), got {points.shape}")
        n = points.shape[0]
        k = self.nsteps
        missing = set(self._fields) - set(point_data)
        extra = set(point_data) - set(self._fields)
        if missing or (extra and k > 0):
            raise ValueError(
                f"point data must have the same fields at every step: expected {sorted(self._fields)}, "
                f"got {sorted(point_data)} (fields can only be added at the first step)")
        specs = dict(self._fields)
        for name in sorted(extra):
            a = np.asarray(point_data[name])
            specs[name] = (a.shape[1:], _stored_dtype(a.dtype))
        arrays = {}
        for name, (shape, dtype) in specs.items():
            a = np.asarray(point_data[name])
            if a.shape not in ((n, *shape), (n, *_stored_tail(shape))):
                raise ValueError(f"point data {name!r}: expected shape {(n, *shape)}, got {a.shape}")
            arrays[name] = a.reshape(n, *_stored_tail(shape)).astype(dtype, copy=False)
        for name in sorted(extra):
            self._add_field(name, *specs[name])
        root = self._root
        if "Points" not in root:
            pdtype = points.dtype if np.issubdtype(points.dtype, np.floating) else np.float64
            self._new_points(root, "Points", (3,), pdtype)
        self._truncate(k)  # drop rows a killed append may have left behind

        steps = root["Steps"]
        p0 = root["Points"].shape[0]
        cell0 = [root[t]["NumberOfCells"][:k].sum() for t in TOPOLOGIES]
        conn0 = [root[t]["NumberOfConnectivityIds"][:k].sum() for t in TOPOLOGIES]
        _put(root["Points"], p0, points)
        _put(root["NumberOfPoints"], k, n)
        ids = np.arange(n + 1, dtype=np.int64)
        for topo in TOPOLOGIES:
            g = root[topo]
            m = n if topo == "Vertices" else 0
            _put(g["NumberOfCells"], k, m)
            _put(g["NumberOfConnectivityIds"], k, m)
            _put(g["Offsets"], g["Offsets"].shape[0], ids[: m + 1])
            _put(g["Connectivity"], g["Connectivity"].shape[0], ids[:m])
        for name, a in arrays.items():
            ds = root["PointData"][name]
            _put(steps["PointDataOffsets"][name], k, ds.shape[0])
            _put(ds, ds.shape[0], a)
        _put(steps["Values"], k, float(time))
        _put(steps["PartOffsets"], k, k)
        _put(steps["NumberOfParts"], k, 1)
        _put(steps["PointOffsets"], k, p0)
        _put(steps["CellOffsets"], k, cell0)
        _put(steps["ConnectivityIdOffsets"], k, conn0)
        self._file.flush()  # data on disk before the step is counted
        steps.attrs["NSteps"] = np.int64(k + 1)
        self._file.flush()

    def _truncate(self, k: int) -> None:
        """Shrink every dataset to exactly the first ``k`` steps."""
        root = self._root
        steps = root["Steps"]
        for ds in _step_datasets(root):
            if ds.shape[0] > k:
                ds.resize(k, axis=0)
        for topo in TOPOLOGIES:
            g = root[topo]
            _shrink(g["Connectivity"], int(g["NumberOfConnectivityIds"][:k].sum()))
            _shrink(g["Offsets"], int(g["NumberOfCells"][:k].sum()) + k)
        npts = root["NumberOfPoints"][:k]
        end = int(steps["PointOffsets"][k - 1] + npts[-1]) if k else 0
        if "Points" in root:
            _shrink(root["Points"], end)
        for name in self._fields:
            off = steps["PointDataOffsets"][name]
            _shrink(root["PointData"][name], int(off[k - 1] + npts[-1]) if k else 0)
        if self.nsteps != k:
            steps.attrs["NSteps"] = np.int64(k)

    def truncate_after(self, time: float) -> int:
        """Drop every step whose time is > ``time`` (for a resume); return the steps kept."""
        later = np.flatnonzero(self.times > time)
        keep = int(later[0]) if later.size else self.nsteps
        self._truncate(keep)
        self._file.flush()
        return keep

    @classmethod
    def open_append(cls, path) -> "VTKHDFWriter":
        """Reopen a file written by this class to append more steps (incomplete rows are cut)."""
        self = cls.__new__(cls)
        self.path = os.fspath(path)
        self._file = h5py.File(self.path, "r+", libver=_LIBVER)
        try:
            root = self._root
            if _attr_str(root.attrs.get("Type")) != "PolyData" or "Steps" not in root:
                raise ValueError(f"{self.path}: not a transient VTKHDF PolyData file")
            ref = root["Vertices/Connectivity"]
            self._compression = ref.compression is not None
            self._fields = {}
            for name, ds in root["PointData"].items():
                shape = tuple(int(s) for s in ds.attrs.get("sphwarp_shape", ds.shape[1:]))
                self._fields[name] = (shape, ds.dtype)
            self._truncate(self.nsteps)
            self._file.flush()
        except BaseException:
            self._file.close()
            raise
        return self

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if self._file.id.valid:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _put(ds, row: int, values) -> None:
    """Write ``values`` (one row, or several stacked along axis 0) at ``row``, growing ``ds``."""
    values = np.asarray(values)
    many = values.ndim == ds.ndim
    count = values.shape[0] if many else 1
    if ds.shape[0] < row + count:
        ds.resize(row + count, axis=0)
    if count:
        ds[row: row + count] = values if many else values[None]


def _shrink(ds, rows: int) -> None:
    if ds.shape[0] > rows:
        ds.resize(rows, axis=0)


def _step_datasets(root):
    steps = root["Steps"]
    yield root["NumberOfPoints"]
    for topo in TOPOLOGIES:
        yield root[topo]["NumberOfCells"]
        yield root[topo]["NumberOfConnectivityIds"]
    for name in ("Values", "PartOffsets", "NumberOfParts", "PointOffsets", "CellOffsets",
                 "ConnectivityIdOffsets"):
        yield steps[name]
    yield from steps["PointDataOffsets"].values()


def _attr_str(value) -> str | None:
    if isinstance(value, (bytes, np.bytes_)):
        return value.decode("ascii")
    return None if value is None else str(value)


def read_vtkhdf(path, steps=None) -> list[dict]:
    """Read a (transient) VTKHDF PolyData file: one dict per step, ``{"time", "points",
    "point_data": {name: array}}``; fields written with an ``sphwarp_shape`` attribute get that
    per-point shape back (tensors (n, 3, 3)). ``steps`` optionally selects step indices.
    A file without ``Steps`` is read as one step at time 0."""
    out = []
    with h5py.File(path, "r") as f:
        root = f["VTKHDF"]
        pd = root.get("PointData", {})
        shapes = {name: tuple(ds.attrs["sphwarp_shape"]) if "sphwarp_shape" in ds.attrs else None
                  for name, ds in pd.items()}
        if "Steps" not in root:
            data = {name: ds[()] for name, ds in pd.items()}
            return [{"time": 0.0, "points": root["Points"][()], "point_data": data}]
        st = root["Steps"]
        nsteps = int(st.attrs["NSteps"])
        nparts = st["NumberOfParts"][:nsteps]
        part0 = st["PartOffsets"][:nsteps]
        pt0 = st["PointOffsets"][:nsteps]
        times = st["Values"][:nsteps]
        counts = root["NumberOfPoints"][()]
        offsets = {name: st["PointDataOffsets"][name][:nsteps] for name in pd}
        for k in range(nsteps) if steps is None else steps:
            n = int(counts[part0[k]: part0[k] + nparts[k]].sum())
            data = {}
            for name, ds in pd.items():
                a = ds[offsets[name][k]: offsets[name][k] + n]
                data[name] = a.reshape(n, *shapes[name]) if shapes[name] is not None else a
            out.append({"time": float(times[k]), "points": root["Points"][pt0[k]: pt0[k] + n],
                        "point_data": data})
    return out
