"""A rank's step with the halo exchange overlapped by the work that needs no fresh ghost.

A step reads its input state's ghost rows (halo.py: the ghosts take their owners' fields first),
but not every launch of it does. What a rank can run while the messages travel
(:meth:`OverlappedStep.step_overlapped`, on the device's stream, between the exchange's start and
its end, halo.py ``HaloExchange.start`` / ``finish``):

- begin_step (and guard_planes) of the owned rows: a pass row by row, reading each row's own
  input fields (kernels/physics/integrate.py);
- on a step that keeps the neighbour list (a Verlet list: no summation density, no adaptive h, no
  boundary planes; ``can_split``), the velocity gradient of the *interior* rows of the list, those
  of owned particles none of whose listed neighbours is a ghost (kernels/neighbors/overlap.py): it
  reads the packed positions, h, half-step velocities and m/rho of the row and its neighbours,
  which begin_step has just written for the owned rows. Whether the list is kept is decided on the
  device after the exchange (its skin check needs the ghosts' new positions); where it is rebuilt,
  the loop after the exchange evaluates every row again from the new list (kernels/neighbors/
  overlap.py), so the early rows cost time, never bits.

Then the exchange's end (the ghost rows of the input state copied in), begin_step of the ghost
rows (and their packed data, kernels/neighbors/overlap.py ``pack_rows``), and the rest of the
one-device step (sphwarp/stepping/stepper.py ``finish_step``), whose velocity-gradient loop
evaluates the rows not done early (:meth:`OverlappedStep.eval_velocity_gradient`). Each row's
result comes from one evaluation with the same inputs in the same order as in the step without
the overlap (on a step that rebuilds the list, the one after the exchange): the two agree to the
bit (tests/test_parallel.py, tests/test_overlap.py).

Everything else of a step reads the neighbours' fields of this step (the per-particle pass reads
the velocity gradient, the momentum loop its results at every neighbour), so it follows the
exchange. On the CPU Warp's launches run on the host as they are made, so the overlap gains
nothing there; it runs there only where asked (engine.py ``OVERLAP``), for the tests.
"""

from __future__ import annotations

from types import SimpleNamespace

import warp as wp

from sphwarp.kernels.neighbors import overlap as overlap_kernels


class OverlappedStep:
    """The overlapped step of a rank's stepper (engine.py ``RankStepper``, a
    sphwarp/stepping/stepper.py ``Stepper`` whose ``signal_rows`` is the owned count)."""

    _split = False  # this evaluation's velocity gradient is split (set inside step_overlapped only)
    _early = False  # and its interior rows ran before the exchange's end
    # The interior rows found at the last split belong to the list the next step starts from:
    # a hint only (a list built since is detected on the device, kernels/neighbors/overlap.py).
    _list_ready = False
    _split_state: SimpleNamespace | None = None

    @property
    def can_split(self) -> bool:
        """Whether the velocity gradient's rows can be split around the exchange: a Verlet list
        read by the list and scan kernels only, with begin_step's packed data (module docstring)."""
        K = self.k_gradient
        return (self.grid.verlet and self.skip_grid and self.pack_in_begin_step and not self.has_planes
                and self.k_gradient.sequence(self.grid.capacity, pack=False, planes=False)
                == [(K.velocity_gradient_list, K.lanes), (K.velocity_gradient_scan, 1)])

    def step(self, state_in, state_out, clock) -> None:
        self._list_ready = False  # (the step without the overlap builds lists without the split)
        super().step(state_in, state_out, clock)

    def step_overlapped(self, state_in, state_out, clock, finish_exchange) -> bool:
        """One step of ``state_in`` into ``state_out`` with the exchange of ``state_in``'s ghosts
        started (halo.py ``HaloExchange.start``); ``finish_exchange()`` ends it. True if the
        interior rows' velocity gradient ran before the exchange's end."""
        n, k = self.n, self.signal_rows
        self.kick_drift(state_in, state_out, clock, 0, k)
        split = self.can_split
        early = split and self._list_ready
        if early:
            self._interior_gradient(state_out, clock)
        finish_exchange()
        if n > k:
            self.kick_drift(state_in, state_out, clock, k, n - k)
            if self.pack_in_begin_step:
                b = state_out
                wp.launch(overlap_kernels.build(self.model.precision).pack_rows, dim=n - k,
                          inputs=[k, b.position, b.velocity, b.smoothing_length, b.density, self.model.mass],
                          outputs=[self.packed_gradient], device=self.device)
        self._split, self._early = split, early
        try:
            self.finish_step(state_in, state_out, clock)
        finally:
            self._split = self._early = False
        self._list_ready = split
        return early

    def refresh_neighbor_list(self) -> None:
        super().refresh_neighbor_list()
        self._list_ready = False

    def grow_neighbor_list(self) -> bool:
        grown = super().grow_neighbor_list()
        if grown:
            self._list_ready = False
        return grown

    def _split_arrays(self) -> SimpleNamespace:
        """The split's device arrays (made at the first split): per list row whether it is
        interior and the two copies of the counts; the build count the interior rows were found
        at (-1: none yet); a ``Neighbours`` struct for the launches with those counts."""
        if self._split_state is None or self._split_state.interior.shape[0] != self.n:
            zeros = dict(dtype=wp.int32, device=self.device)
            skip = overlap_kernels.SKIP
            self._split_state = SimpleNamespace(
                interior=wp.zeros(self.n, **zeros), count_interior=wp.full(self.n, skip, **zeros),
                count_boundary=wp.zeros(self.n, **zeros), seen=wp.full(1, -1, **zeros),
                neighbours=self.k_gradient.Neighbours())
        return self._split_state

    def _neighbours_counting(self, clock, count: wp.array):
        """The pair loops' ``Neighbours`` (``neighbour_args``) with the row counts ``count``."""
        nb, mine = self.neighbour_args(clock), self._split_arrays().neighbours
        for name in ("grid", "nbr", "nbr_capacity", "nbr_owner", "h_max", "planes"):
            setattr(mine, name, getattr(nb, name))
        mine.nbr_count = count
        return mine

    def _gradient_list(self, nb, inputs: list) -> None:
        K = self.k_gradient
        wp.launch(K.velocity_gradient_list, dim=K.lanes * self.n, inputs=[nb, *inputs[1:]], device=self.device,
                  block_dim=self.pair_block_dim)

    def _interior_gradient(self, out, clock) -> None:
        """The velocity gradient of the interior rows of the list the step starts from, into
        ``out`` (the step's output state, its owned rows begun)."""
        s = self._split_arrays()
        inputs = self.gradient_inputs(out.position, out.velocity, out.density, out.smoothing_length, clock, out)
        self._gradient_list(self._neighbours_counting(clock, s.count_interior), inputs)

    def eval_velocity_gradient(self, x, v, rho, h, clock, out, packed: bool = False) -> None:
        """Inside an overlapped step with the split: the rows not evaluated early (all of them
        where the list was rebuilt since), the interior rows found anew where it was; else the
        one-device loop (sphwarp/stepping/stepper.py)."""
        if not self._split:
            super().eval_velocity_gradient(x, v, rho, h, clock, out, packed=packed)
            return
        K, g, s = overlap_kernels.build(self.model.precision), self.grid, self._split_arrays()
        wp.launch(K.split_rows, dim=self.n,
                  inputs=[g.count, g.owner, g.nbr, g.capacity, g.lanes, self.signal_rows, g.build_count, s.seen,
                          int(self._early)],
                  outputs=[s.interior, s.count_interior, s.count_boundary], device=self.device)
        wp.launch(K.mark_seen, dim=1, inputs=[g.build_count], outputs=[s.seen], device=self.device)
        inputs = self.gradient_inputs(x, v, rho, h, clock, out)
        self._gradient_list(self._neighbours_counting(clock, s.count_boundary), inputs)
        nb = self.neighbour_args(clock)  # the true counts: the scan kernel's rows, the overflowing ones
        wp.launch(self.k_gradient.velocity_gradient_scan, dim=self.n, inputs=[nb, *inputs[1:]], device=self.device,
                  block_dim=self.pair_block_dim)
