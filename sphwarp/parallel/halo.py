"""Ghost particles: which particles of other ranks a rank needs, and their refresh.

A rank's particles are its owned ones, then its ghosts (copies of particles other ranks own), in
one set of arrays. A step's pair loops reach one interaction radius each: the velocity gradient of
a ghost must be right where an owned particle's momentum equation reads that ghost's stress, so
the ghosts span two layers of width ``w`` (three with summation density, whose density the
velocity gradient reads at its neighbours): the list's search radius 2 h_max (1 + skin) plus a
margin for motion (engine.py rebuilds before any particle has moved half the margin).
Distances are measured to the rank's box (decompose.py), which holds its owned particles when the
ghosts are chosen, so the selection is a superset of every particle within reach.

Before every step each ghost takes every state field the step reads of its owner (engine.py
``STEP_INPUTS``), to the bit (the exchange below):
the step's per-particle passes then reproduce the owner's values, and its pair sums differ from
the owner's by the summation order only. What the ghosts of the outer layer compute with missing
neighbours is never read by an owned particle and is overwritten at the next refresh.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sphwarp.parallel.decompose import box_distance

#: pair loops a step's owned particles depend on through their neighbours (velocity gradient, then
#: momentum); summation density adds one (the velocity gradient reads the neighbours' m/rho)
LAYERS = 2


@dataclasses.dataclass
class RankPlan:
    """One rank's particles after a decomposition, by their global ids (the particle's index in
    the scenario's order; :func:`plans`: slots of one array of all particles).

    Attributes:
        owned: (n_owned,) ids of the particles this rank integrates (local slots 0 .. n_owned - 1).
        ghosts: (n_ghosts,) ids of its ghosts; local slot n_owned + k is ghosts[k].
        recv: peer rank -> the local ghost slots it refreshes, in message order.
        send: peer rank -> the local owned slots that peer's ghosts copy, in message order.
    """

    owned: np.ndarray
    ghosts: np.ndarray
    recv: dict[int, np.ndarray]
    send: dict[int, np.ndarray]

    @property
    def slots(self) -> np.ndarray:
        """Whole-run slot of every local slot (owned, then ghosts)."""
        return np.concatenate([self.owned, self.ghosts])


def plans(x: np.ndarray, labels: np.ndarray, boxes: np.ndarray, width: float, layers: int = LAYERS) -> list[RankPlan]:
    """The plan of every rank: owned particles by ``labels``, ghosts within ``layers * width`` (m)
    of the rank's box (``boxes``, decompose.py), and the exchange lists between each pair of ranks,
    from one array of all particles: the serial form of the selection a rebuild makes by
    all-to-all (engine.py ``RankEngine.rebuild``), kept as its reference (tests/test_parallel.py)."""
    size = boxes.shape[0]
    slots = np.arange(x.shape[0])
    owned = [slots[labels == r] for r in range(size)]
    local_of = np.empty(x.shape[0], dtype=np.int64)  # each particle's slot on its owner
    for r in range(size):
        local_of[owned[r]] = np.arange(owned[r].size)
    out = [RankPlan(owned[r], np.empty(0, np.int64), {}, {}) for r in range(size)]
    for r in range(size):
        other = slots[labels != r]
        ghosts = other[box_distance(x[other], boxes[r]) <= layers * width]
        out[r].ghosts = ghosts
        owner = labels[ghosts]
        for o in np.unique(owner):
            mine = owner == o
            out[r].recv[int(o)] = owned[r].size + np.flatnonzero(mine)
            out[int(o)].send[r] = local_of[ghosts[mine]]
    return out


class HaloExchange:
    """Refreshes the ghosts of one rank's state from their owners (the fields given, to the bit).

    Per field and step: the rows the neighbours need gathered on the device into one buffer
    (kernels/neighbors/reorder.py's gathers) and copied to the host (pinned memory on CUDA); one
    message per peer and field, sent from that buffer's slice for the peer and received straight
    into the ghosts' host buffer where the peer's ghosts take consecutive slots (as a rebuild gives
    them, engine.py), else into a buffer scattered to their slots; then each field's ghost rows
    copied into the array's ghost slots (n_owned, n_owned + 1, ...) in one copy. On the CPU the
    send buffers are the device buffers. :meth:`refresh` does it at once; :meth:`start` and
    :meth:`finish` in two halves, between which the device works (overlap.py)."""

    def __init__(self, comm, plan: RankPlan, arrays: list, gather_for):
        import warp as wp

        self.comm, self.plan, self.gather_for = comm, plan, gather_for
        dev = arrays[0].device
        self.cuda = dev.is_cuda
        self.n_owned, self.n_ghosts = plan.owned.size, plan.ghosts.size
        self.peers = sorted(plan.send)
        bounds = np.cumsum([0] + [plan.send[p].size for p in self.peers])
        self.bounds = {p: (int(bounds[k]), int(bounds[k + 1])) for k, p in enumerate(self.peers)}
        self.n_send = int(bounds[-1])
        self.send_index = wp.array(self._send_index(plan), dtype=wp.int32, device=dev)

        def host(n, dtype):
            return wp.empty(n, dtype=dtype, device="cpu", pinned=self.cuda)

        self.send_dev = [wp.empty(self.n_send, dtype=a.dtype, device=dev) for a in arrays]
        self.send_host = [host(self.n_send, a.dtype) for a in arrays] if self.cuda else self.send_dev
        self.ghost_host = [host(self.n_ghosts, a.dtype) for a in arrays]
        send_views = [h.numpy() for h in self.send_host]
        ghost_views = [g.numpy() for g in self.ghost_host]
        self.sends = {p: [v[lo:hi] for v in send_views] for p, (lo, hi) in self.bounds.items()}
        self.recvs, self.scatter = {}, {}
        for p, idx in plan.recv.items():
            rows = np.asarray(idx, dtype=np.int64) - self.n_owned
            if rows.size == 0 or np.array_equal(rows, np.arange(rows[0], rows[0] + rows.size)):
                lo = int(rows[0]) if rows.size else 0
                self.recvs[p] = [g[lo:lo + rows.size] for g in ghost_views]
            else:
                self.recvs[p] = [np.empty((rows.size, *g.shape[1:]), dtype=g.dtype) for g in ghost_views]
                self.scatter[p] = rows
        self.ghost_views = ghost_views

    def _send_index(self, plan: RankPlan) -> np.ndarray:
        """The owned slots every peer's ghosts copy, peer after peer (int32)."""
        index = np.concatenate([plan.send[p] for p in self.peers]) if self.peers else np.empty(0)
        return index.astype(np.int32)

    def moved(self, plan: RankPlan) -> None:
        """The owned particles changed slots (engine.py ``reorder``): ``plan.send`` names the new
        slots of the same particles, peer by peer as before."""
        self.send_index.assign(self._send_index(plan))

    def refresh(self, arrays: list) -> None:
        """Copy into the ghost slots of ``arrays`` (this rank's state fields, in the order given at
        construction) their owners' values."""
        import warp as wp

        self._gather(arrays)
        if self.n_send and self.cuda:
            wp.synchronize_device(arrays[0].device)
        self.comm.exchange_fields(self.sends, self.recvs)
        self._store(arrays)

    # -- the refresh in two halves, around work that needs no ghost (overlap.py ``step_overlapped``) --
    def start(self, arrays: list) -> None:
        """The first half of :meth:`refresh`: the send rows gathered and, on CUDA, their copy to
        the host queued on a stream of the exchange's own (after the gathers, an event), so that
        the device's work launched after this runs beside the copies and while :meth:`finish`
        waits for the messages; the receives posted. That work may write the owned rows of other
        arrays than ``arrays`` and must not read the ghost rows of ``arrays``. The ghosts' host
        buffers are free here: the step before ended in a host synchronisation (its time step's
        reduction), so the last copy out of them is done."""
        stream = self._copy_stream(arrays)
        self._gather(arrays, stream)
        self._ready = self._record(stream, "sent") if stream is not None and self.n_send else None
        self._receives = self.comm.post_receives(self.recvs)

    def finish(self, arrays: list) -> None:
        """The second half: the sends posted once the gathered rows are on the host (the event of
        :meth:`start`; the device's work goes on), every message waited for, the ghost rows
        copied into ``arrays`` (on CUDA on the exchange's stream, which the device's stream then
        waits for: what is launched after this sees the ghosts)."""
        import warp as wp

        if self._ready is not None:
            wp.synchronize_event(self._ready)
        self.comm.wait_all(self._receives + self.comm.post_sends(self.sends))
        self._receives = []
        self._store(arrays, self._copy_stream(arrays))

    def _copy_stream(self, arrays: list):
        """The CUDA stream of the two halves' copies (made once), None on the CPU."""
        import warp as wp

        if not self.cuda:
            return None
        if getattr(self, "_stream", None) is None:
            self._stream, self._events = wp.Stream(arrays[0].device), {}
        return self._stream

    def _record(self, stream, name: str):
        """An event (one per ``name``, made once) recorded on ``stream`` now."""
        import warp as wp

        if name not in self._events:
            self._events[name] = wp.Event(stream.device)
        return stream.record_event(self._events[name])

    def _gather(self, arrays: list, stream=None) -> None:
        """The rows every peer's ghosts copy, into the send buffers (on CUDA: queued, with the
        copies to the host; with ``stream``, those on it once the gathers are done)."""
        import warp as wp

        if not self.n_send:
            return
        for a, dbuf in zip(arrays, self.send_dev):
            wp.launch(self.gather_for(a.dtype), dim=self.n_send, inputs=[a, self.send_index], outputs=[dbuf],
                      device=a.device)
        if self.cuda:
            if stream is not None:
                stream.wait_event(self._record(wp.get_stream(arrays[0].device), "gathered"))
            for dbuf, hbuf in zip(self.send_dev, self.send_host):
                wp.copy(hbuf, dbuf, stream=stream)

    def _store(self, arrays: list, stream=None) -> None:
        """The received rows into the ghost slots of ``arrays`` (scattered first where a peer's
        ghosts are not consecutive); with ``stream``, copied on it, the device's stream waiting."""
        import warp as wp

        for p, rows in self.scatter.items():
            for g, buf in zip(self.ghost_views, self.recvs[p]):
                g[rows] = buf
        if self.n_ghosts:
            for a, g in zip(arrays, self.ghost_host):
                wp.copy(a, g, dest_offset=self.n_owned, count=self.n_ghosts, stream=stream)
            if stream is not None:
                wp.get_stream(arrays[0].device).wait_event(self._record(stream, "stored"))
