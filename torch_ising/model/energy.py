"""Energy and local fields of batched states.

E(s) = -sum_i (h_i + I_i) s_i - sum_{i<j} J_ij s_i s_j, where I (B, N) is an optional
external input (nonzero only on input units such as sensors;
[protocol: Glauber dynamics][glauber-dynamics]). Local field H_i = h_i + I_i + sum_j J_ij s_j.
"""

from __future__ import annotations

import torch

from torch_ising.model.params import IsingParams
from torch_ising._utils.validation import check_float_tensor, check_shape, check_spins

__all__ = ["energy", "local_fields", "check_field"]


def check_field(field: torch.Tensor | None, params: IsingParams) -> torch.Tensor | None:
    """External input: None or a finite (B, N) tensor of the parameters' dtype and device."""
    if field is None:
        return None
    check_float_tensor("field", field, ndim=2)
    check_shape("field", field, (params.batch_size, params.n_units))
    if field.dtype != params.dtype or field.device != params.device:
        raise TypeError(f"field must be {params.dtype} on {params.device}, got "
                        f"{field.dtype} on {field.device}")
    return field


def local_fields(state: torch.Tensor, params: IsingParams,
                 field: torch.Tensor | None = None) -> torch.Tensor:
    """H (B, N) = h + I + J s for states (B, N)."""
    check_spins("state", state, params.batch_size, params.n_units, params.h)
    check_field(field, params)
    H = params.h + torch.bmm(params.J, state.unsqueeze(-1)).squeeze(-1)
    return H if field is None else H + field


def energy(state: torch.Tensor, params: IsingParams,
           field: torch.Tensor | None = None) -> torch.Tensor:
    """E (B,) of states (B, N); the pair sum counts each i<j once (J is symmetric)."""
    check_spins("state", state, params.batch_size, params.n_units, params.h)
    check_field(field, params)
    h = params.h if field is None else params.h + field
    pair = torch.bmm(params.J, state.unsqueeze(-1)).squeeze(-1)
    return -(h * state).sum(-1) - 0.5 * (pair * state).sum(-1)
