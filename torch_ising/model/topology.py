"""Which units exist, how they are grouped, and which pairs may be coupled.

A [`Topology`][] names groups of units (``sensors``, ``hidden``, ``motors``, or any
user-defined groups), holds the boolean coupling mask they imply and the mask of units whose
field is learnable. The constructors cover the paper's architectures; any symmetric boolean
mask with a zero diagonal defines a valid topology, so other Boltzmann architectures
(layered, RBM-like, sparse random graphs) are one ``Topology.from_mask`` call away.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from collections.abc import Mapping, Sequence

import torch

__all__ = ["Topology", "embodied", "layered", "fully_connected", "square_lattice", "bipartite"]


@dataclass(frozen=True)
class Topology:
    """Named unit groups and the couplings they allow.

    Attributes:
        coupling_mask: (N, N) bool, symmetric, False on the diagonal; True where J_ij may be
            nonzero.
        groups: group name -> tuple of unit indices (in order). Groups may overlap or leave
            units out; they are labels used by analyses (e.g. the entropy of the hidden units).
        field_mask: (N,) bool; True where the field h_i is learnable (the paper keeps sensor
            fields at 0).
        input_units: indices of the units that receive an external input I_i (the sensors).
    """

    coupling_mask: torch.Tensor
    groups: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    # Given as None (every field learnable), it is replaced by an all-True mask in
    # __post_init__, so a Topology's field_mask is always a tensor; the dataclass field is
    # typed by what readers see.
    field_mask: torch.Tensor = None  # type: ignore[assignment]
    input_units: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        mask = self.coupling_mask
        if not isinstance(mask, torch.Tensor):
            mask = torch.as_tensor(mask)
        if mask.dtype != torch.bool:
            raise TypeError(f"coupling_mask must be a bool tensor, got dtype {mask.dtype}")
        if mask.ndim != 2 or mask.shape[0] != mask.shape[1]:
            raise ValueError(f"coupling_mask must have shape (N, N), got {tuple(mask.shape)}")
        if mask.shape[0] < 1:
            raise ValueError("coupling_mask must describe at least one unit")
        if not torch.equal(mask, mask.T):
            raise ValueError("coupling_mask must be symmetric")
        if bool(mask.diagonal().any()):
            raise ValueError("coupling_mask must be False on the diagonal (no self-couplings)")
        mask = mask.cpu()
        n = mask.shape[0]
        fmask = self.field_mask
        if fmask is None:
            fmask = torch.ones(n, dtype=torch.bool)
        fmask = torch.as_tensor(fmask).cpu()
        if fmask.dtype != torch.bool or fmask.shape != (n,):
            raise ValueError(f"field_mask must be a bool tensor of shape ({n},), got "
                             f"{fmask.dtype} {tuple(fmask.shape)}")
        groups = {str(k): tuple(int(i) for i in v) for k, v in dict(self.groups).items()}
        for name, idx in list(groups.items()) + [("input_units", tuple(self.input_units))]:
            bad = [i for i in idx if not 0 <= i < n]
            if bad:
                raise ValueError(f"group {name!r} has unit indices {bad} outside 0..{n - 1}")
        object.__setattr__(self, "coupling_mask", mask)
        object.__setattr__(self, "field_mask", fmask)
        object.__setattr__(self, "groups", groups)
        object.__setattr__(self, "input_units", tuple(int(i) for i in self.input_units))

    @property
    def n_units(self) -> int:
        """Number of units N."""
        return int(self.coupling_mask.shape[0])

    def group(self, name: str) -> tuple[int, ...]:
        """Indices of the units in group ``name``."""
        try:
            return self.groups[name]
        except KeyError:
            raise KeyError(f"no group {name!r}; groups are {sorted(self.groups)}") from None

    def n_couplings(self) -> int:
        """Number of free couplings (pairs i<j allowed by the mask)."""
        return int(self.coupling_mask.triu(1).sum())

    @classmethod
    def from_mask(cls, mask: torch.Tensor, groups: Mapping[str, Sequence[int]] | None = None,
                  field_mask: torch.Tensor | None = None,
                  input_units: Sequence[int] = ()) -> Topology:
        """Any user-defined architecture: a symmetric boolean (N, N) mask with zero diagonal."""
        named = {k: tuple(v) for k, v in (groups or {}).items()}
        return cls(torch.as_tensor(mask), named, field_mask,  # type: ignore[arg-type]
                   tuple(input_units))


def fully_connected(n_units: int) -> Topology:
    """All-to-all couplings among ``n_units`` units (the isolated networks of paper Fig. 2)."""
    _check_count("n_units", n_units, minimum=1)
    mask = ~torch.eye(n_units, dtype=torch.bool)
    return Topology(mask, {"all": tuple(range(n_units))})


def embodied(n_hidden: int, n_sensors: int = 4, n_motors: int = 2) -> Topology:
    """The paper's controller: sensors, then hidden, then motors
    ([protocol: embodied agents][embodied-agents]).

    Couplings exist only sensor-hidden, hidden-hidden and hidden-motor; sensor fields are not
    learnable; sensors receive the external input.
    """
    _check_count("n_hidden", n_hidden, minimum=1)
    _check_count("n_sensors", n_sensors, minimum=0)
    _check_count("n_motors", n_motors, minimum=0)
    n = n_sensors + n_hidden + n_motors
    sensors = tuple(range(n_sensors))
    hidden = tuple(range(n_sensors, n_sensors + n_hidden))
    motors = tuple(range(n_sensors + n_hidden, n))
    is_hidden = torch.zeros(n, dtype=torch.bool)
    is_hidden[list(hidden)] = True
    # A pair is allowed when at least one end is hidden.
    mask = (is_hidden[:, None] | is_hidden[None, :]) & ~torch.eye(n, dtype=torch.bool)
    field_mask = torch.ones(n, dtype=torch.bool)
    field_mask[list(sensors)] = False
    groups = {"sensors": sensors, "hidden": hidden, "motors": motors, "all": tuple(range(n))}
    return Topology(mask, groups, field_mask, sensors)


def layered(n_hidden: int, n_sensors: int = 4, n_motors: int = 2,
            n_layers: int = 2) -> Topology:
    """A layered controller: sensors -> h1 -> ... -> h_L -> motors, couplings only between
    consecutive layers (none within a layer). A factory with [`embodied`][]'s signature, so
    ``TrainingConfig(topology=layered)`` trains it.

    The ``n_hidden`` hidden units are split into ``n_layers`` layers as evenly as possible
    (earlier layers take the remainder); groups ``sensors``, ``h1`` .. ``hL``, ``hidden`` (all
    of them), ``motors``, ``all``. Sensor fields are not learnable; sensors receive the input.
    4 sensors, 2 + 2 hidden, 2 motors: 8 + 4 + 4 = 16 couplings (``embodied(4)``: 30).
    """
    _check_count("n_hidden", n_hidden, minimum=1)
    _check_count("n_sensors", n_sensors, minimum=1)
    _check_count("n_motors", n_motors, minimum=1)
    _check_count("n_layers", n_layers, minimum=1)
    if n_layers > n_hidden:
        raise ValueError(f"n_layers ({n_layers}) must be <= n_hidden ({n_hidden})")
    sizes = [n_hidden // n_layers + (1 if k < n_hidden % n_layers else 0)
             for k in range(n_layers)]
    bounds = [0, n_sensors]
    for size in sizes + [n_motors]:
        bounds.append(bounds[-1] + size)
    n = bounds[-1]
    mask = torch.zeros(n, n, dtype=torch.bool)
    for k in range(len(bounds) - 2):  # layer k to layer k + 1
        mask[bounds[k]:bounds[k + 1], bounds[k + 1]:bounds[k + 2]] = True
    mask = mask | mask.T
    field_mask = torch.ones(n, dtype=torch.bool)
    field_mask[:n_sensors] = False
    groups = {"sensors": tuple(range(n_sensors))}
    for k in range(n_layers):
        groups[f"h{k + 1}"] = tuple(range(bounds[k + 1], bounds[k + 2]))
    groups["hidden"] = tuple(range(n_sensors, n_sensors + n_hidden))
    groups["motors"] = tuple(range(n - n_motors, n))
    groups["all"] = tuple(range(n))
    return Topology(mask, groups, field_mask, groups["sensors"])


def square_lattice(size: int) -> Topology:
    """Periodic ``size`` x ``size`` nearest-neighbour lattice; site index = x + size * y."""
    _check_count("size", size, minimum=2)
    n = size * size
    mask = torch.zeros(n, n, dtype=torch.bool)
    for y in range(size):
        for x in range(size):
            i = x + size * y
            for j in (((x + 1) % size) + size * y, x + size * ((y + 1) % size)):
                if i != j:
                    mask[i, j] = mask[j, i] = True
    return Topology(mask, {"all": tuple(range(n))})


def bipartite(n_visible: int, n_hidden: int) -> Topology:
    """Restricted-Boltzmann-machine layout: visible-hidden couplings only."""
    _check_count("n_visible", n_visible, minimum=1)
    _check_count("n_hidden", n_hidden, minimum=1)
    n = n_visible + n_hidden
    layer = torch.zeros(n, dtype=torch.bool)
    layer[n_visible:] = True
    mask = layer[:, None] ^ layer[None, :]
    groups = {"visible": tuple(range(n_visible)), "hidden": tuple(range(n_visible, n)),
              "all": tuple(range(n))}
    return Topology(mask, groups)


def _check_count(name: str, value: int, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
