"""Persistent embodied chains on a compiled kernel, with state recording inside the kernel.

A beta sweep or a Zipf run advances thousands of chains for millions of sweeps and records
what they visit. Going through [`run`][torch_ising.sampler.core.run] for
every sweep pays a tensor-to-array conversion and a numba parallel-region
launch per call (~2 ms for 30 chains on an idle 2-core machine, up to ~25 ms under load). A
*session* keeps the chains' arrays where the kernel works on them and calls the kernel
directly: [`KernelSession.call`][] runs n sweeps in one call, optionally summing the height
and counting states ([`KernelHistograms`][]). This module is the public face of those
kernel calls; nothing outside [`torch_ising.sampler.backends`][] calls a kernel function itself.

Each compiled backend carries its session factory
([`torch_ising.sampler.registry.Backend.session`][]): [`numba_session`][] (``"numba"``, CPU
tensors), [`cuda_session`][]
(``"numba-cuda"``: CUDA tensors with the numba-cuda package, or CPU tensors under numba's CUDA
simulator, which is how it is tested without a GPU) and
[`torch_ising.sampler.backends.numba_lanes.LaneSession.create`][] (``"numba-lanes"``, with its
own layout and streams). A factory returns
None when that backend cannot run this embodiment (no compiled form, one that does not fit
the chains, or, on CUDA, one whose functions do not compile there); for an explicit backend
name the caller turns that into an error, so nothing falls back silently. Both sessions seed
every chain's xoshiro stream from one draw of the generator and run one first sweep that they
then undo (it compiles the kernel and checks its signature), so the CPU and CUDA sessions give
the same chain streams.
"""

from __future__ import annotations

import numpy as np
import torch

from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.model.params import IsingParams
from torch_ising.sampler.backends.histogram_layout import HistogramLayout

__all__ = ["KernelSession", "CudaKernelSession", "KernelHistograms", "numba_session",
           "cuda_session", "kernel_form", "stream_seed"]


def kernel_form(embodiment: Embodiment, env: torch.Tensor):
    """(kernel environment, height_ok) of ``embodiment`` for the compiled kernels, or
    (None, False) when it has no compiled form (``numba_cpu.kernel_environment``). The
    kernel's height is the form's, so ``height_ok`` is True whenever there is one."""
    from torch_ising.sampler.backends.numba_cpu import kernel_environment
    kenv = kernel_environment(embodiment, env)
    return (kenv, True) if kenv is not None else (None, False)


def stream_seed(generator: torch.Generator) -> int:
    """One draw of the generator seeds every chain's xoshiro stream (both sessions)."""
    return int(torch.randint(0, 2 ** 62, (1,), generator=generator, device=generator.device))


def numba_session(params: IsingParams, beta: torch.Tensor, embodiment: Embodiment,
                  state: torch.Tensor, env: torch.Tensor, field: torch.Tensor,
                  generator: torch.Generator) -> KernelSession | None:
    """The ``"numba"`` backend's session factory (CPU tensors): a [`KernelSession`][], or
    None when the embodiment has no compiled form (``kernel``)."""
    return KernelSession.create(params, beta, embodiment, state, env, field, generator)


def cuda_session(params: IsingParams, beta: torch.Tensor, embodiment: Embodiment,
                 state: torch.Tensor, env: torch.Tensor, field: torch.Tensor,
                 generator: torch.Generator) -> CudaKernelSession | None:
    """The ``"numba-cuda"`` backend's session factory: CUDA tensors on a usable GPU, or CPU
    tensors under numba's CUDA simulator (how the kernel is tested without a GPU)."""
    return CudaKernelSession.create(params, beta, embodiment, state, env, field, generator,
                                    simulated=True)


class KernelSession:
    """Direct calls of the numba embodied kernel on persistent numpy arrays (CPU tensors).

    ``state`` (B, N), ``env_state`` (B, D) and ``field`` (B, N) are tensors sharing memory with
    the kernel's arrays: copy them before keeping them. ``height_ok``: the kernel's height is the
    embodiment's (so [`call`][] may sum it).
    """

    @classmethod
    def create(cls, params: IsingParams, beta: torch.Tensor, embodiment: Embodiment,
               state: torch.Tensor, env: torch.Tensor, field: torch.Tensor,
               generator: torch.Generator) -> KernelSession | None:
        """The session, or None when the chains are not on the CPU or the kernel cannot run
        this embodiment."""
        if state.device.type != "cpu":
            return None
        try:
            import numba
        except ImportError:  # numba is optional at run time: no CPU session without it
            return None

        from torch_ising.sampler.backends import numba_cpu as nc
        from torch_ising.sampler.backends._rng import seed_states
        kenv, height_ok = kernel_form(embodiment, env)
        if kenv is None:
            return None
        self = cls()
        self.kenv, self.height_ok = kenv, height_ok

        def f64(x: torch.Tensor) -> np.ndarray:  # a private float64 copy
            return np.array(x.detach().to(torch.float64).numpy(), dtype=np.float64)
        self.s, self.I, self.e = f64(state), f64(field), f64(env)
        self.J, self.h = f64(params.J), f64(params.h)
        self.two_beta = f64(2.0 * beta.to(torch.float64))
        b, n = self.s.shape
        self.rng = seed_states(stream_seed(generator), b)
        e1, e3 = np.zeros(0), np.zeros((0, 0, 0))
        i2, i3 = np.zeros((0, 0), dtype=np.int64), np.zeros((0, 0, 0), dtype=np.int64)
        self.e1 = e1
        self.head = (np.zeros(n, dtype=np.bool_),)
        self.mid = (self.rng, False, i3, e3, nc.LOCAL_FIELD == "incremental", True,
                    self.e, kenv.packed, np.asarray(embodiment.sensor_units, dtype=np.int64),
                    np.asarray(embodiment.motor_units, dtype=np.int64))
        self.no_stats = (False, False, i2, i3, e1, e1, e1)
        self.no_recording = nc.NO_RECORDING
        self.run, self.numba = kenv.run, numba  # the body's generated kernel
        self.state = torch.from_numpy(self.s)
        self.env_state = torch.from_numpy(self.e)
        self.field = torch.from_numpy(self.I)
        self.step()  # compiles and checks the signature now
        # the first sweep must not be lost: undo by restoring the start
        self.s[:], self.e[:], self.I[:] = f64(state), f64(env), f64(field)
        return self

    @staticmethod
    def zeros(shape: tuple, dtype: torch.dtype) -> torch.Tensor:
        """A zeroed tensor where this kernel's arrays live."""
        return torch.zeros(shape, dtype=dtype)

    @staticmethod
    def array(t: torch.Tensor):
        """The kernel's view of a tensor from [`zeros`][torch_ising.model.params.IsingParams.zeros]
        (zero-copy)."""
        return t.numpy()

    def step(self) -> None:
        """One sweep of every chain."""
        # One thread: a parallel-region launch per single-sweep call costs more than the
        # sweep itself for small batches (up to ~25 ms when the cores are busy).
        threads = self.numba.get_num_threads()
        if threads != 1:
            self.numba.set_num_threads(1)
        try:
            self.call(1)
        finally:
            if threads != 1:
                self.numba.set_num_threads(threads)

    def call(self, n_sweeps: int, sum_height: torch.Tensor | None = None,
             max_height: torch.Tensor | None = None, recording: tuple | None = None) -> None:
        """``n_sweeps`` sweeps in one kernel call (numba's thread count), optionally adding
        heights to sum_height/max_height (B,) float64 and recording states (the kernel's
        trailing ``do_hist ... codes`` arguments, arrays from [`array`][]; default off)."""
        do_behaviour = sum_height is not None
        if do_behaviour:
            sum_height, max_height = sum_height.numpy(), max_height.numpy()
        self.run(self.s, self.J, self.h, self.I, self.two_beta, *self.head, n_sweeps,
                 *self.mid, *self.no_stats,
                 do_behaviour, sum_height if do_behaviour else self.e1,
                 max_height if do_behaviour else self.e1,
                 *(self.no_recording if recording is None else recording))


class CudaKernelSession:
    """Direct launches of the numba-cuda embodied kernel on persistent device tensors: the
    GPU twin of [`KernelSession`][], with the same seeding and so the same chain streams."""

    @classmethod
    def create(cls, params: IsingParams, beta: torch.Tensor, embodiment: Embodiment,
               state: torch.Tensor, env: torch.Tensor, field: torch.Tensor,
               generator: torch.Generator, simulated: bool = False
               ) -> CudaKernelSession | None:
        """The session, or None without a usable GPU (``simulated``: CPU tensors under
        numba's CUDA simulator) or when the kernel cannot run this embodiment."""
        try:
            from torch_ising.sampler.backends import numba_cuda as ncu
            from torch_ising.sampler.backends._cuda_kernels import SIMULATOR, run_cuda_kernel
        except ImportError:  # no numba-cuda package: no CUDA session
            return None
        from torch_ising.sampler.backends._rng import seed_states
        from torch_ising.sampler.backends.numba_cpu import LOCAL_FIELD
        simulated = simulated and SIMULATOR and state.device.type == "cpu"
        if not simulated and not (state.device.type == "cuda" and ncu.cuda_usable()):
            return None
        kenv, height_ok = kernel_form(embodiment, env)
        if kenv is None:
            return None
        self = cls()
        self.device, self.kenv, self.height_ok = state.device, kenv, height_ok
        self._ncu, self.run = ncu, run_cuda_kernel
        self.kernel = ncu.body_cuda_kernel(kenv)
        self.launch = ncu._Launch(state.device)
        self.incremental = LOCAL_FIELD == "incremental"

        def f64(x: torch.Tensor) -> torch.Tensor:  # a private float64 copy
            return x.detach().to(device=state.device, dtype=torch.float64, copy=True)
        self.s, self.I, self.e = f64(state), f64(field), f64(env)
        self.J, self.h = f64(params.J), f64(params.h)
        self.two_beta = f64(2.0 * beta.to(torch.float64))
        b, n = self.s.shape
        seed = stream_seed(generator)
        self.clamped = torch.zeros(n, dtype=torch.bool, device=state.device)
        self.sensors = torch.as_tensor(np.asarray(embodiment.sensor_units, np.int64),
                                       device=state.device)
        self.motors = torch.as_tensor(np.asarray(embodiment.motor_units, np.int64),
                                      device=state.device)
        self.packed = torch.as_tensor(kenv.packed, device=state.device)
        with self.launch.context() as stream:
            self.rng = self.launch.rng(seed_states(seed, b), stream)
        self.state, self.env_state, self.field = self.s, self.e, self.I
        start = (self.s.clone(), self.e.clone(), self.I.clone())
        if not ncu.compiles(self.step, embodiment):  # compiles and checks the signature now
            return None
        # the first sweep must not be lost: undo by restoring the start (as KernelSession)
        self.s.copy_(start[0])
        self.e.copy_(start[1])
        self.I.copy_(start[2])
        return self

    def zeros(self, shape: tuple, dtype: torch.dtype) -> torch.Tensor:
        """A zeroed tensor on the chains' device."""
        return torch.zeros(shape, dtype=dtype, device=self.device)

    def array(self, t: torch.Tensor):
        """The kernel's zero-copy view of a tensor from
        [`zeros`][torch_ising.model.params.IsingParams.zeros]."""
        return self._ncu._array(t)

    def step(self) -> None:
        """One sweep of every chain."""
        self.call(1)

    def call(self, n_sweeps: int, sum_height: torch.Tensor | None = None,
             max_height: torch.Tensor | None = None, recording: tuple | None = None) -> None:
        """As [`KernelSession.call`][], with tensors on the device (recording's arrays from
        [`array`][])."""
        a, launch = self._ncu._array, self.launch
        with launch.context() as stream:
            f1 = launch.dummy(torch.float64, 1)
            i2, i3 = launch.dummy(torch.int64, 2), launch.dummy(torch.int64, 3)
            f3 = launch.dummy(torch.float64, 3)
            behaviour = sum_height is not None
            self.run(a(self.s), a(self.J), a(self.h), a(self.I), a(self.two_beta),
                     a(self.clamped), n_sweeps, self.rng, False, i3, f3, self.incremental,
                     True, a(self.e), a(self.packed), a(self.sensors), a(self.motors),
                     False, False, i2, i3, f1, f1, f1, behaviour,
                     a(sum_height) if behaviour else f1, a(max_height) if behaviour else f1,
                     *(launch.no_recording() if recording is None else recording),
                     stream=stream, kernel=self.kernel)


# Histogram a group densely inside the kernel up to 2^16 states per chain (the paper's limit
# for the hidden units); a larger group (Zipf's full state) too while the tables (chains x
# 2^units x 8 bytes) fit this budget: a Zipf run of N = 22 units (N_h = 16), 10 chains,
# takes 336 MB. At most one remaining group has its codes written by the kernel and counted
# in torch.
MAX_DENSE_UNITS = 16
KERNEL_DENSE_BYTES = 1 << 30


class KernelHistograms:
    """State counting inside a session's kernel (``run_kernel``'s ``do_hist`` / ``do_codes``):
    dense counts of the groups that fit, per-sweep codes of at most one remaining group
    (counted into the recording's histogram after every call), heights summed by the kernel.

    Made by [`plan`][] for a [`Recording`][torch_ising.sampler.recorders.Recording]; the sampler
    calls [`record`][], and [`fold_into`][] moves the kernel-side sums into the recording.
    """

    @classmethod
    def plan(cls, groups: dict[str, tuple[int, ...]], batch: int, chunk: int
             ) -> KernelHistograms | None:
        """The kernel's share of counting ``groups`` for ``batch`` chains, or None when the
        kernel cannot count them (more than one group too large for a dense table, or no
        numba)."""
        dense = {g: u for g, u in groups.items() if len(u) <= MAX_DENSE_UNITS}
        big = {g: u for g, u in groups.items() if len(u) > MAX_DENSE_UNITS}
        for g in sorted(big, key=lambda g: len(big[g])):
            width = sum(2 ** len(u) for u in dense.values()) + 2 ** len(big[g])
            if len(big[g]) <= 30 and 8 * batch * width <= KERNEL_DENSE_BYTES:
                dense[g] = big.pop(g)
        if len(big) > 1:
            return None
        try:
            from torch_ising.sampler.backends import numba_cpu  # noqa: F401  (the kernel that counts)
        except ImportError:  # no numba: the sampler packs the states in torch
            return None
        self = cls()
        self.dense_names = list(dense)
        self.layout = HistogramLayout(list(dense.values()))
        self.big_name = next(iter(big), None)
        self.code_units = np.asarray(big.get(self.big_name, ()), dtype=np.int64)
        self.batch, self.chunk = batch, chunk
        # allocated on first use, where the kernel's arrays live
        self.table = self.codes = self.sum_height = self.max_height = None
        self.count = 0
        return self

    def _allocate(self, kernel: KernelSession | CudaKernelSession) -> None:
        # arrays the kernel does not use (no dense group, no big group) get one element: a
        # device array may not be empty
        self.table = kernel.zeros((self.batch, self.layout.width) if self.layout.width
                                  else (1, 1), torch.int64)
        n_words = -(-len(self.code_units) // 63)
        self.codes = kernel.zeros((self.chunk, self.batch, n_words) if n_words
                                  else (1, 1, 1), torch.int64)
        self.sum_height = kernel.zeros((self.batch,), torch.float64)
        self.max_height = kernel.zeros((self.batch,), torch.float64).fill_(-np.inf)
        # the kernel reads the layout from its own memory too
        self._layout = tuple(
            kernel.array(kernel.zeros(x.shape, torch.int64).copy_(torch.from_numpy(x))
                         if x.size else kernel.zeros((1,) * x.ndim, torch.int64))
            for x in (self.layout.units, self.layout.sizes, self.layout.offsets,
                      self.code_units))

    def record(self, kernel: KernelSession | CudaKernelSession, warmup: int, sweeps: int,
               recording, bar=None) -> None:
        """``warmup`` unrecorded then ``sweeps`` recorded sweeps of ``kernel``'s chains."""
        if self.table is None:
            self._allocate(kernel)
        if warmup:
            kernel.call(warmup)
        units, sizes, offsets, code_units = self._layout
        big = recording.histograms[self.big_name] if self.big_name is not None else None
        rec = (len(self.dense_names) > 0, units, sizes, offsets, kernel.array(self.table),
               big is not None, code_units, kernel.array(self.codes))
        left = sweeps
        while left > 0:
            t = min(self.chunk, left)
            kernel.call(t, self.sum_height, self.max_height, rec)
            if big is not None:
                big.update(self.codes[:t].transpose(0, 1).contiguous())
            left -= t
            self.count += t
            if bar is not None:
                bar.update(t)
        if recording.histograms is not None:
            recording.fused_counts += sweeps

    def fold_into(self, recording) -> None:
        """Add the kernel-side counts and height sums to ``recording``'s accumulators."""
        if self.table is None or self.count == 0:
            return
        for g, c in zip(self.dense_names, self.layout.split(self.table), strict=False):
            recording.histograms[g].add_table(c, self.count)
        if recording.behaviour is not None:
            recording.behaviour.merge_sums(self.count, self.sum_height, self.max_height)
