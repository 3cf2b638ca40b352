"""Every numeric input of the long runs, declared once with its bounds.

One job: the table [`BOUNDS`][] (one [`Bound`][] per input: its kind, lowest and highest
value, unit and meaning) and the checks built from it. The command line builds its numeric
flags from these declarations ([`cli_flag`][]: the type, the range in the help text, the
error argparse prints), and the library functions behind the commands check the same
declarations ([`check`][]), so a value the command line refuses is refused by the API too,
with the same message naming the flag.

Where the upper bounds come from:

* counts of work (sweeps, warm-up sweeps, trials, learning steps, sweeps per unit, steps or
  trials between checkpoints and resets) stop at [`MAX_SWEEPS`][] = 10^12: at 10^9
  single-spin updates per second a run of 10^12 sweeps of one spin takes 11 days, and the
  paper's longest count is 10^6. A larger count is a run that cannot finish; it is refused
  before anything runs, as is a run whose total work (e.g. trials x sweeps) exceeds it
  ([`check_total`][]). Every count then also fits an int64 (2^63 - 1 ~ 9.2 x 10^18), the
  integer type of the chains' counters and of the files.
* networks and agents per size (one file each) stop at [`MAX_FILES`][] = 10^4, betas of a
  curve at 10^6.
* the other sizes (units, replicas) stop at [`MAX_UNITS`][] = 2^31 - 1,
  the largest length of one tensor dimension every kernel indexes with int32; long before
  that the memory preflight ([`torch_ising.runs.memory.check_memory`][]) refuses a run
  whose arrays cannot fit, so the real limit is the machine's memory.
* real numbers must be finite; inverse temperatures lie in [10^-6, 100] ([`MIN_BETA`][],
  [`MAX_BETA`][]: the range where the exact lattice values are computable and anything
  happens; the paper's betas lie in [0.1, 10]); the learning rate is > 0 and stops at
  10^3 (the paper's is 0.01; a correlation moves by at most 2 per step, so one step of
  mu = 10^3 may already move J to the divergence bound below). Training clips |h|, |J|
  (paper: 2), so a large rate is legitimate there; unclipped learning stops with
  [`LearningDivergedError`][torch_ising.learning.rules.LearningDivergedError] once |h| or |J| passes
  [`MAX_PARAMETER`][] = 10^3 (learned critical networks stay below 10) or turns
  non-finite, before the parameters are kept, checkpointed or written.

Refusals are ``InputError`` (a ValueError): the command
line prints them in one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any
from collections.abc import Callable

import numpy as np

from torch_ising._utils.validation import InputError

__all__ = ["Bound", "BOUNDS", "MAX_SWEEPS", "MAX_UNITS", "MAX_FILES", "MAX_PARAMETER",
           "MIN_BETA",
           "MAX_BETA", "check",
           "check_total", "cli_flag", "bounds_table"]

#: The most sweeps (or trials, steps, ...) one count, or one run's total, may ask for.
MAX_SWEEPS = 10 ** 12
#: The largest size-like input (units, agents, networks, betas, replicas): 2^31 - 1.
MAX_UNITS = 2 ** 31 - 1
#: Networks or agents per size: each is one file, checked against the folder's manifest
#: before a run and written after it; 10^4 per size keeps that preflight to seconds and a
#: folder listable (the paper: 10).
MAX_FILES = 10 ** 4
#: Inverse temperatures lie in [MIN_BETA, MAX_BETA]: below 10^-6 the spins are independent to
#: float precision, and the lattice's exact (Kaufman) values divide by sinh(2 beta J)^2, which
#: underflows to 0 near beta = 10^-154; above 100 every model here is frozen (the lattice's
#: nearest-neighbour correlation is 1 to 15 digits from beta = 10) and cosh(2 beta J) of the
#: exact values overflows past beta ~ 269.
MIN_BETA, MAX_BETA = 1e-6, 100.0
#: Learning stops with an error when |h| or |J| passes this (learned critical networks stay
#: below 10; see [`torch_ising.learning.rules`][]).
MAX_PARAMETER = 1e3


def _show(value: float | int) -> str:
    """10^12 rather than 1000000000000; 2^31 - 1 as itself."""
    if isinstance(value, int) and value >= 10 ** 4:
        exp = round(math.log10(value))
        if 10 ** exp == value:
            return f"10^{exp}"
        exp2 = value.bit_length()
        if value == 2 ** exp2 - 1:
            return f"2^{exp2} - 1"
    if isinstance(value, float):
        if value > 0 and (value >= 1e3 or value <= 1e-3) and math.log10(value).is_integer():
            return f"10^{int(math.log10(value))}"
        return f"{value:g}"
    return str(value)


@dataclass(frozen=True)
class Bound:
    """One numeric input: ``name`` is its flag without the dashes (``sweeps-per-unit``).

    ``kind`` int or float. int: ``low <= value <= high``. float: finite and, with
    ``low_open``, ``low < value`` (else ``low <= value``), and ``value <= high``.
    ``unit`` and ``help`` say what it counts and means (shown in ``--help``).
    """

    name: str
    kind: type
    low: float
    high: float
    unit: str
    help: str
    low_open: bool = False

    @property
    def flag(self) -> str:
        return f"--{self.name}"

    @property
    def range_text(self) -> str:
        """``1 .. 10^12`` or ``> 0 .. 10^6``."""
        if self.kind is int:
            return f"{_show(int(self.low))} .. {_show(int(self.high))}"
        low = f"> {_show(float(self.low))}" if self.low_open else _show(float(self.low))
        return f"{low} .. {_show(float(self.high))}"

    def _problem(self, value: Any) -> str | None:
        if self.kind is int:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                return f"must be a whole number in {self.range_text}"
            if not self.low <= int(value) <= self.high:
                return f"must be in {self.range_text} ({self.unit})"
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                             np.floating)):
            return f"must be a number in {self.range_text}"
        v = float(value)
        if not math.isfinite(v):
            return f"must be a finite number in {self.range_text}"
        if (v <= self.low if self.low_open else v < self.low) or v > self.high:
            return f"must be in {self.range_text} ({self.unit})"
        return None

    def check(self, value: Any, as_name: str | None = None) -> Any:
        """``value`` as an int or float, or [`InputError`][] naming the flag (and
        ``as_name``, the library argument, when it is spelt otherwise)."""
        problem = self._problem(value)
        if problem is not None:
            who = self.flag if as_name is None or as_name == self.name.replace("-", "_") \
                else f"{as_name} ({self.flag})"
            raise InputError(f"{who} {problem}, got {_given(value)}")
        return int(value) if self.kind is int else float(value)

    def parse(self, text: str) -> Any:
        """Parse a command-line value (argparse ``type``): the reason goes to argparse,
        which prints ``argument --flag: ...`` and exits with status 2."""
        try:
            value = int(text.strip(), 10) if self.kind is int else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a {'whole number' if self.kind is int else 'number'}; give "
                f"one in {self.range_text} ({self.unit})") from None
        problem = self._problem(value)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{problem}, got {_given(value)}")
        return value


def _given(value: Any) -> str:
    """A huge int is shown by its size, not by its 5000 digits."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) \
            and abs(int(value)) >= 10 ** 15:
        return f"a number of {len(str(abs(int(value))))} digits (~{float(value):.3g})" \
            if abs(int(value)) < 10 ** 308 else f"a number of {len(str(abs(int(value))))} digits"
    return repr(value) if not isinstance(value, (int, float)) else str(value)


def _counts(name: str, low: int, unit: str, help: str) -> Bound:
    return Bound(name, int, low, MAX_SWEEPS, unit, help)


def _sizes(name: str, low: int, unit: str, help: str, high: int = MAX_UNITS) -> Bound:
    return Bound(name, int, low, high, unit, help)


_TABLE = [
    _counts("sweeps", 1, "sweeps", "measured sweeps (lattice, heat capacity) or sweeps per "
                                   "trial (train)"),
    _counts("warmup", 0, "sweeps", "warm-up sweeps before measuring"),
    _counts("trials", 1, "trials", "learning steps of the embodied agents"),
    _counts("steps", 1, "steps", "learning steps of the isolated networks"),
    _counts("sweeps-per-unit", 1, "sweeps per unit per step",
            "sweeps per learning step, per unit: N times this"),
    _counts("checkpoint-every", 1, "steps, trials or sweeps", "work between checkpoints"),
    _counts("reset-every", 1, "trials", "trials between resets of network and environment"),
    _sizes("hidden", 1, "units", "hidden-layer size N_h"),
    _sizes("agents", 1, "agents", "agents per size", high=MAX_FILES),
    _sizes("networks", 1, "networks", "networks per size", high=MAX_FILES),
    _sizes("per-shard", 1, "networks or agents", "networks or agents per shard",
           high=MAX_FILES),
    _sizes("sizes", 2, "units", "network size N"),
    # L^2 sites must fit one int32-indexed dimension: L <= 46340.
    _sizes("size", 2, "sites per side", "lattice side L", high=46340),
    _sizes("replicas", 1, "chains", "independent chains"),
    _sizes("betas", 1, "betas", "number of inverse temperatures", high=10 ** 6),
    _sizes("workers", 1, "processes", "Dask worker processes", high=65536),
    _sizes("cores", 1, "cores", "cores per worker", high=65536),
    Bound("beta", float, MIN_BETA, MAX_BETA, "inverse temperature", "inverse temperature"),
    Bound("beta-min", float, MIN_BETA, MAX_BETA, "inverse temperature", "smallest beta"),
    Bound("beta-max", float, MIN_BETA, MAX_BETA, "inverse temperature", "largest beta"),
    Bound("learning-rate", float, 0.0, 1e3, "per step", "learning rate mu", low_open=True),
]

#: name (the flag without dashes) -> its declaration.
BOUNDS: dict[str, Bound] = {b.name: b for b in _TABLE}


def check(name: str, value: Any, as_name: str | None = None) -> Any:
    """``value`` checked against the declaration of ``name`` (``BOUNDS[name]``)."""
    return BOUNDS[name].check(value, as_name)


def check_total(total: int, what: str) -> None:
    """Refuse a run whose total work (``what``: the product and the flags behind it) passes
    [`MAX_SWEEPS`][]: it could not finish."""
    if total > MAX_SWEEPS:
        raise InputError(f"{what} = {_given(int(total))} sweeps in all, more than the "
                         f"{_show(MAX_SWEEPS)} a run can finish; use smaller counts")


def cli_flag(name: str, *, default: Any = None, help: str | None = None,
             **kwargs: Any) -> dict[str, Any]:
    """The ``add_argument`` keywords of the flag declared as ``name``: its type (the
    declared check), the range in the help text and a metavar; ``kwargs`` pass through."""
    bound = BOUNDS[name]
    text = help or bound.help
    return dict(type=_named(bound.parse, "int" if bound.kind is int else "float"),
                default=default, help=f"{text} [{bound.range_text}]",
                metavar=kwargs.pop("metavar", name.split("-")[0].upper()), **kwargs)


def _named(fn: Callable[[str], Any], name: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return fn(text)
    parse.__name__ = name  # argparse names the type in its messages
    return parse


def bounds_table() -> str:
    """The declarations as a Markdown table (for the documentation)."""
    rows = ["| input | kind | range | unit | meaning |", "|---|---|---|---|---|"]
    for b in _TABLE:
        rows.append(f"| `{b.flag}` | {b.kind.__name__} | {b.range_text} | {b.unit} | "
                    f"{b.help} |")
    return "\n".join(rows)
