"""Streaming statistics over sweeps, without storing samples (the accumulators of
[`torch_ising.sampler.recorders`][]).

Accumulates, per chain, sums of s_i, s_i s_j and of the energy (shifted by the first
measured energy, so the variance does not suffer from cancellation). Accumulators are float64
whatever the sampling dtype.
"""

from __future__ import annotations

import torch

__all__ = ["SweepStatistics", "BehaviourStatistics"]


class SweepStatistics:
    """Running means, correlations and energy moments of B chains of N units.

    Args:
        batch_size: B.
        n_units: N.
        device: where the accumulators live (that of the chains).
        correlations: also accumulate the (B, N, N) second moments (costs B N^2 per sample).
    """

    def __init__(self, batch_size: int, n_units: int, device: torch.device | str | None = None,
                 correlations: bool = True) -> None:
        self.batch_size, self.n_units = int(batch_size), int(n_units)
        self.count = 0
        f64 = dict(dtype=torch.float64, device=device)
        self.sum_s = torch.zeros(batch_size, n_units, **f64)
        self.sum_ss = torch.zeros(batch_size, n_units, n_units, **f64) if correlations else None
        self.energy_shift = torch.zeros(batch_size, **f64)
        self.sum_e = torch.zeros(batch_size, **f64)
        self.sum_e2 = torch.zeros(batch_size, **f64)

    def update(self, state: torch.Tensor, energy: torch.Tensor | None = None) -> None:
        """Add one sample per chain: state (B, N) of +-1, energy (B,) or None."""
        s = state.to(torch.float64)
        self.sum_s += s
        if self.sum_ss is not None:
            self.sum_ss.baddbmm_(s.unsqueeze(2), s.unsqueeze(1))
        if energy is not None:
            e = energy.to(torch.float64)
            if self.count == 0:
                self.energy_shift = e.clone()
            d = e - self.energy_shift
            self.sum_e += d
            self.sum_e2 += d * d
        self.count += 1

    def merge_sums(self, count: int, sum_s: torch.Tensor, sum_ss: torch.Tensor | None,
                   energy_shift: torch.Tensor, sum_e: torch.Tensor, sum_e2: torch.Tensor) -> None:
        """Fold in sums accumulated elsewhere (e.g. inside a compiled kernel).

        ``sum_e`` and ``sum_e2`` must be relative to ``energy_shift`` (B,).
        """
        if count <= 0:
            return
        if self.count == 0:
            self.energy_shift = energy_shift.to(torch.float64).clone()
        else:
            # Re-express the incoming moments relative to our shift.
            delta = energy_shift.to(torch.float64) - self.energy_shift
            sum_e2 = sum_e2 + 2 * delta * sum_e + count * delta * delta
            sum_e = sum_e + count * delta
        self.sum_s += sum_s.to(torch.float64)
        if self.sum_ss is not None and sum_ss is not None:
            self.sum_ss += sum_ss.to(torch.float64)
        self.sum_e += sum_e.to(torch.float64)
        self.sum_e2 += sum_e2.to(torch.float64)
        self.count += int(count)

    def _need(self) -> None:
        if self.count == 0:
            raise ValueError("no samples accumulated yet")

    @property
    def means(self) -> torch.Tensor:
        """m_i = <s_i>, (B, N)."""
        self._need()
        return self.sum_s / self.count

    @property
    def correlations(self) -> torch.Tensor:
        """Raw correlations <s_i s_j>, (B, N, N) (diagonal 1)."""
        self._need()
        if self.sum_ss is None:
            raise ValueError("correlations were not accumulated (correlations=False)")
        return self.sum_ss / self.count

    @property
    def connected_correlations(self) -> torch.Tensor:
        """C_ij = <s_i s_j> - <s_i><s_j>, (B, N, N)."""
        m = self.means
        return self.correlations - m.unsqueeze(2) * m.unsqueeze(1)

    @property
    def energy_mean(self) -> torch.Tensor:
        """<E>, (B,)."""
        self._need()
        return self.energy_shift + self.sum_e / self.count

    @property
    def energy_var(self) -> torch.Tensor:
        """Var E = <E^2> - <E>^2 (population form), (B,)."""
        self._need()
        mean_d = self.sum_e / self.count
        return (self.sum_e2 / self.count - mean_d * mean_d).clamp_min(0.0)

    def heat_capacity(self, beta: torch.Tensor | float) -> torch.Tensor:
        """C = beta^2 Var E, (B,). Divide by N for the per-unit value of paper Fig. 2."""
        beta = torch.as_tensor(beta, dtype=torch.float64, device=self.sum_e.device)
        return beta * beta * self.energy_var


class BehaviourStatistics:
    """Running mean and maximum of the environment's height per chain (B,)."""

    def __init__(self, batch_size: int, device: torch.device | str | None = None) -> None:
        self.count = 0
        self.sum_height = torch.zeros(batch_size, dtype=torch.float64, device=device)
        self.max_height = torch.full((batch_size,), -torch.inf, dtype=torch.float64,
                                     device=device)

    def update(self, height: torch.Tensor) -> None:
        """Add one height sample (B,) per chain."""
        h = height.to(torch.float64)
        self.sum_height += h
        self.max_height = torch.maximum(self.max_height, h)
        self.count += 1

    def merge_sums(self, count: int, sum_height: torch.Tensor, max_height: torch.Tensor) -> None:
        """Fold in sums accumulated elsewhere (e.g. inside a compiled kernel)."""
        if count <= 0:
            return
        self.sum_height += sum_height.to(torch.float64)
        self.max_height = torch.maximum(self.max_height, max_height.to(torch.float64))
        self.count += int(count)

    @property
    def mean_height(self) -> torch.Tensor:
        """(B,) mean height over the recorded sweeps."""
        if self.count == 0:
            raise ValueError("no samples accumulated yet")
        return self.sum_height / self.count
