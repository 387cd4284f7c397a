"""The MPI job as sphwarp sees it: rank, size, the collectives it uses, and the fatal-error path.

mpi4py is imported here only, lazily, and only where installed (``pip install 'sphwarp[mpi]'``);
without it, or in a job of one rank, :func:`world` gives :class:`SerialComm`, and the run is the
one-device run of sphwarp/simulation.py, untouched.
"""

from __future__ import annotations

import sys
import traceback

import numpy as np


class SerialComm:
    """One rank, no MPI."""

    rank = 0
    size = 1
    local_rank = 0

    def bcast(self, value):
        return value

    def gather(self, value):
        return [value]

    def allgather(self, value):
        return [value]

    def alltoallv(self, send: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return send, np.asarray(counts, dtype=np.int64)

    def allreduce(self, values: np.ndarray, op: str = "sum") -> np.ndarray:
        return np.array(values, dtype=np.float64)

    def allreduce_min(self, values: np.ndarray) -> np.ndarray:
        return np.array(values, dtype=np.float64)

    def barrier(self) -> None:
        pass

    def abort(self, code: int = 1) -> None:
        sys.exit(code)


class MPIComm:
    """A wrapper of mpi4py's ``COMM_WORLD``: pickled messages for plans and control, buffers (NumPy
    arrays) for the halo exchange, the reductions and the particles that travel at a rebuild
    (:meth:`alltoallv`: the migrants, the ghosts)."""

    def __init__(self, comm, MPI):
        self.comm = comm
        self.MPI = MPI
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.local_rank = comm.Split_type(MPI.COMM_TYPE_SHARED).Get_rank()

    def bcast(self, value):
        """``value`` of rank 0 on every rank."""
        return self.comm.bcast(value, root=0)

    def gather(self, value):
        """Every rank's ``value`` as a list on rank 0 (None elsewhere)."""
        return self.comm.gather(value, root=0)

    def scatter(self, values):
        """Rank r gets ``values[r]`` of rank 0."""
        return self.comm.scatter(values, root=0)

    def allgather(self, value):
        """Every rank's ``value`` as a list on every rank (pickled: small values)."""
        return self.comm.allgather(value)

    def alltoallv(self, send: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bytes to every rank (``MPI_Alltoallv``, no pickling): ``send`` (uint8, contiguous) holds
        ``counts[r]`` bytes for rank r, rank after rank; returns the bytes this rank gets, sender
        after sender, and how many from each (int64). mpi4py passes counts past 2**31 as MPI-4
        large counts."""
        counts = np.ascontiguousarray(counts, dtype=np.int64)
        got = np.empty_like(counts)
        self.comm.Alltoall(counts, got)
        recv = np.empty(int(got.sum()), dtype=np.uint8)
        displs = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        got_displs = np.concatenate([[0], np.cumsum(got)[:-1]]).astype(np.int64)
        self.comm.Alltoallv([np.ascontiguousarray(send), (counts, displs), self.MPI.BYTE],
                            [recv, (got, got_displs), self.MPI.BYTE])
        return recv, got

    def allreduce(self, values: np.ndarray, op: str = "sum") -> np.ndarray:
        """The element-wise ``op`` ("sum", "min" or "max") over the ranks of a float64 array."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        out = np.empty_like(values)
        self.comm.Allreduce(values, out, op={"sum": self.MPI.SUM, "min": self.MPI.MIN, "max": self.MPI.MAX}[op])
        return out

    def allreduce_min(self, values: np.ndarray) -> np.ndarray:
        """The element-wise minimum over the ranks of a float64 array."""
        return self.allreduce(values, "min")

    def barrier(self) -> None:
        self.comm.Barrier()

    def exchange_fields(self, sends: dict[int, list[np.ndarray]], recvs: dict[int, list[np.ndarray]]) -> None:
        """Point-to-point, one message per peer and field: ``sends[p][f]`` to rank p, ``recvs[p][f]``
        (preallocated, contiguous: views of the ghosts' host buffers) filled from rank p's
        ``sends[rank][f]``; the field's index is the message's tag."""
        self.wait_all(self.post_receives(recvs) + self.post_sends(sends))

    def post_receives(self, recvs: dict[int, list[np.ndarray]]) -> list:
        """The receives of :meth:`exchange_fields`, posted without waiting (``recvs`` as there, not
        to be read before :meth:`wait_all` of the requests returned)."""
        return [self.comm.Irecv(buf, source=p, tag=100 + f) for p, bufs in recvs.items() for f, buf in enumerate(bufs)]

    def post_sends(self, sends: dict[int, list[np.ndarray]]) -> list:
        """The sends of :meth:`exchange_fields`, posted without waiting (``sends`` as there, not to
        be written before :meth:`wait_all` of the requests returned)."""
        return [self.comm.Isend(buf, dest=p, tag=100 + f) for p, bufs in sends.items() for f, buf in enumerate(bufs)]

    def wait_all(self, requests: list) -> None:
        """Until every request of :meth:`post_receives` and :meth:`post_sends` has completed."""
        self.MPI.Request.Waitall(requests)

    def abort(self, code: int = 1) -> None:
        self.comm.Abort(code)


def world():
    """The job's communicator: :class:`MPIComm` under mpiexec with more than one rank, else
    :class:`SerialComm` (also where mpi4py is not installed)."""
    try:
        from mpi4py import MPI
    except ImportError:
        return SerialComm()
    if MPI.COMM_WORLD.Get_size() == 1:
        return SerialComm()
    return MPIComm(MPI.COMM_WORLD, MPI)


def fatal(comm, where: str, err: BaseException) -> None:
    """A rank failed where the others may be waiting in a collective: print which rank, what and
    the traceback, then take the whole job down (``MPI_Abort``), so that no rank hangs."""
    print(f"sphwarp: rank {comm.rank} of {comm.size} failed {where}: {type(err).__name__}: {err}; "
          "stopping every rank (MPI_Abort)", file=sys.stderr)
    traceback.print_exception(err, file=sys.stderr)
    sys.stderr.flush()
    comm.abort(1)
