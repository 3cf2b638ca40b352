"""Property-based hostile inputs: every numeric flag of every subcommand, and the numeric
arguments of the main API entry points, drawn across and beyond their declared bounds
(:mod:`torch_ising._utils.bounds`).

Properties, for every drawn value:

* a value outside its declaration: exit status 2 (the API: an InputError / ValueError /
  TypeError) whose last line names the flag, no traceback, no output written;
* a value inside it: a correct run (exit 0, the output written) when it is cheap, else the
  run passes every check and reaches its computation (a stub stops it there), or is refused
  by a preflight (memory, total work) with exit 2 and one line naming a flag;
* never exit 1 (a bug), a traceback, or a case running past :data:`CASE_LIMIT_S` (a hang).

The oracle of "inside" is written here independently of the library's checks (integers in
``[low, high]`` written in decimal; finite numbers above ``low`` and at most ``high``), so
the suite tests the declarations, not only the code that reads them. Cases run in this
process (``torch_ising.cli.main``) with tiny sizes; examples per test are bounded so the
suite stays within CI time.
"""

from __future__ import annotations

import collections
import json
import math
import os
import re
import signal
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import event as _hypothesis_event  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from torch_ising._utils.bounds import BOUNDS, Bound  # noqa: E402
from torch_ising.cli import main  # noqa: E402

#: The most seconds one case may take (a tiny run is well under it; more is a hang).
CASE_LIMIT_S = 30
#: The memory the preflight sees during the suite: runs it lets through stay light on a
#: shared CI machine, and the preflight's refusals are drawn more often.
MEMORY_BYTES = 2 * 2 ** 30
EXAMPLES = 25
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


#: (command or entry point, outcome) -> cases, written to $TORCH_ISING_HOSTILE_REPORT (a JSON
#: file) when that is set, for the count of generated cases per command.
OUTCOMES: collections.Counter = collections.Counter()
_CURRENT = ["?"]


def event(what: str) -> None:
    _hypothesis_event(what)
    OUTCOMES[(_CURRENT[0], what)] += 1


@pytest.fixture(scope="module", autouse=True)
def _report_outcomes():
    yield
    path = os.environ.get("TORCH_ISING_HOSTILE_REPORT")
    if path:
        rows = [{"command": c, "outcome": o, "cases": n} for (c, o), n in sorted(OUTCOMES.items())]
        Path(path).write_text(json.dumps(rows, indent=1))


class Reached(BaseException):
    """Raised by the stub of a computation: every check before it passed."""


class Hang(BaseException):
    """A case ran past CASE_LIMIT_S."""


@contextmanager
def time_limit(seconds: float):
    def _raise(signum, frame):
        raise Hang(f"a case ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


# --- the oracle: is a command-line text inside a declaration? ------------------------------

def inside(bound: Bound, text: str) -> bool:
    """Independent of Bound.parse: decimal integers in [low, high]; finite floats in
    (low, high] (or [low, high])."""
    if bound.kind is int:
        if not re.fullmatch(r"\s*[+-]?\d+\s*", text):
            return False
        return bound.low <= int(text) <= bound.high
    try:
        v = float(text)
    except ValueError:
        return False
    if not math.isfinite(v):
        return False
    return (v > bound.low if bound.low_open else v >= bound.low) and v <= bound.high


def texts(bound: Bound) -> st.SearchStrategy[str]:
    """Values across and beyond ``bound``, as the command line would receive them."""
    if bound.kind is int:
        lo, hi = int(bound.low), int(bound.high)
        numbers = st.one_of(st.integers(lo - 3, lo + 3), st.integers(hi - 2, hi + 2),
                            st.integers(-2 ** 70, 2 ** 70),
                            st.sampled_from([2 ** 63 - 1, 2 ** 63, 2 ** 64, 10 ** 30, -2 ** 63,
                                             10 ** 400]))
        junk = st.sampled_from(["1.5", "1e3", "", "abc", "0x10", " 7", "nan", "inf", "-", "+3",
                                "٣"])
        return st.one_of(numbers.map(str), junk)
    hi = float(bound.high)
    numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                        st.floats(min_value=0.0, max_value=hi * 2),
                        st.sampled_from([0.0, -0.0, 5e-324, hi, math.nextafter(hi, math.inf),
                                         -1.0]))
    junk = st.sampled_from(["nan", "inf", "-inf", "1e400", "-1e400", "", "one", "0x1p3",
                            "1_000"])
    return st.one_of(numbers.map(repr), junk)


# --- the subcommands: a tiny valid run, the flags, what is cheap, what to stub ----------------

def _net(folder: Path) -> Path:
    path = folder / "net.npz"
    if not path.exists():
        np.savez(path, h=np.zeros(3), J=np.triu(np.full((3, 3), 0.2), 1))
    return path


#: Per command: (argv given the case's folder and its output path, output path of the
#: folder, {flag: largest value that is cheap to run for real (None: never run it)},
#: stubs: (module, attribute) replaced by a function raising Reached when a case is not
#: cheap).
COMMANDS: dict[str, tuple[Callable[[Path, Path], list[str]], Callable[[Path], Path],
                          dict[str, float | None], list[tuple[str, str]]]] = {
    "lattice-correlations": (
        lambda d, out: ["lattice-correlations", "--size", "4", "--sweeps", "5", "--warmup",
                        "0", "--quiet", "--out", str(out)],
        lambda d: d / "x.npz",
        {"size": 8, "sweeps": 50, "warmup": 50, "replicas": 4, "beta": math.inf,
         "checkpoint-every": math.inf},
        [("torch_ising.lattice.correlations", "simulate")]),
    "learn-networks": (
        lambda d, out: ["learn-networks", "--sizes", "3", "--networks", "1", "--steps", "1",
                        "--sweeps-per-unit", "2", "--quiet", "--backend", "torch",
                        "--out", str(out)],
        lambda d: d / "run",
        {"sizes": 5, "networks": 3, "steps": 3, "sweeps-per-unit": 5,
         "learning-rate": math.inf, "checkpoint-every": math.inf, "per-shard": math.inf,
         "workers": None},
        [("torch_ising.experiments.isolated_learning", "learn_shard"),
         ("torch_ising.experiments.isolated_learning", "make_executor")]),
    "train": (
        lambda d, out: ["train", "--env", "acrobot", "--hidden", "1", "--agents", "1",
                        "--trials", "1", "--sweeps", "2", "--quiet", "--backend", "torch",
                        "--out", str(out)],
        lambda d: d / "run",
        {"hidden": 3, "agents": 3, "trials": 3, "sweeps": 5, "reset-every": math.inf,
         "checkpoint-every": math.inf, "per-shard": math.inf, "workers": None},
        [("torch_ising.agents.training", "train_embodied"),
         ("torch_ising.experiments.agent_training", "make_executor")]),
    "heat-capacity": (
        lambda d, out: ["heat-capacity", str(_net(d)), "--betas", "2", "--sweeps", "5",
                        "--warmup", "0", "--quiet", "--backend", "torch", "--out", str(out)],
        lambda d: d / "hc.npz",
        {"betas": 4, "beta-min": math.inf, "beta-max": math.inf, "sweeps": 50, "warmup": 50,
         "workers": None},
        [("torch_ising.experiments.heat_capacity", "run_shards"),
         ("torch_ising.commands.heat_capacity", "make_executor")]),
    "reproduce": (
        lambda d, out: ["reproduce", "--plan", "--preset", "smoke"],
        lambda d: d / "never",
        {"cores": None, "workers": None},
        [("torch_ising.commands.reproduce", "plan_text")]),
}

CASES = [(command, flag) for command, (_, _, flags, _) in COMMANDS.items() for flag in flags]


def _flag_argv(argv: list[str], flag: str, text: str) -> list[str]:
    """``argv`` with ``--flag`` set to ``text`` (as ``--flag=text``, so that a text starting
    with a dash is a value, not an option)."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] == f"--{flag}":
            i += 2                      # the flag and its value
            continue
        out.append(argv[i])
        i += 1
    return out + [f"--{flag}={text}"]


def _cheap(command: str, flag: str, text: str) -> bool:
    limit = COMMANDS[command][2][flag]
    if limit is None:
        return False
    if math.isinf(limit):
        return True
    return int(text) <= limit


def run_case(command: str, flag: str, text: str, monkeypatch, capsys) -> None:
    _CURRENT[0] = command
    build, out_of, _, stubs = COMMANDS[command]
    bound = BOUNDS[flag]
    ok = inside(bound, text)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        out = out_of(folder)
        argv = _flag_argv(build(folder, out), flag, text)
        stubbed = ok and not _cheap(command, flag, text)
        with monkeypatch.context() as m:
            m.setattr("torch_ising.runs.memory.machine_memory_bytes", lambda device=None:
                      MEMORY_BYTES)
            if stubbed:
                for module, name in stubs:
                    def reached(*args, **kwargs):
                        raise Reached()
                    m.setattr(f"{module}.{name}", reached)
            reached_compute = False
            with time_limit(CASE_LIMIT_S):
                try:
                    code = main(argv)
                except SystemExit as exc:
                    code = int(exc.code or 0)
                except Reached:
                    reached_compute, code = True, None
        err = capsys.readouterr().err
        last = [line for line in err.strip().splitlines() if line.strip()]
        last = last[-1] if last else ""
        where = f"{command} --{flag}={text!r}: code {code}, stderr {err[-600:]!r}"
        assert "Traceback" not in err and code != 1, where
        if not ok:
            event("outside: refused")
            assert code == 2 and f"--{flag}" in last, where
            assert not out.exists(), where       # nothing written from a refused input
            return
        if reached_compute:
            event("inside: checks passed, computation reached (stub)")
            return
        if code == 2:   # a preflight refusal (memory, total work, divergence): one line
            event("inside: refused by a preflight")
            assert re.search(r"--[a-z]", last), where
            if "diverged" not in last:
                assert not out.exists(), where
            return
        event("inside: ran")
        assert code == 0, where
        if command != "reproduce":
            assert out.exists(), where


@pytest.mark.parametrize("command,flag", CASES, ids=[f"{c}--{f}" for c, f in CASES])
def test_every_numeric_flag_across_and_beyond_its_bounds(command, flag, monkeypatch, capsys):
    @SETTINGS
    @given(text=texts(BOUNDS[flag]))
    def check(text: str) -> None:
        run_case(command, flag, text, monkeypatch, capsys)

    check()


# --- the API entry points -------------------------------------------------------------------

def values() -> st.SearchStrategy[Any]:
    """Python values a caller might pass for a number."""
    return st.one_of(st.integers(-3, 6), st.integers(-2 ** 70, 2 ** 70),
                     st.sampled_from([2 ** 63, 2 ** 31, 10 ** 12, 10 ** 12 + 1, 0, -1]),
                     st.floats(allow_nan=True, allow_infinity=True),
                     st.booleans(), st.none(), st.text(max_size=3),
                     st.integers(-2 ** 63, 2 ** 63 - 1).map(np.int64))


def value_inside(bound: Bound, value: Any) -> bool:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return False
    if bound.kind is int:
        return isinstance(value, (int, np.integer)) and bound.low <= int(value) <= bound.high
    if not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    v = float(value)
    return math.isfinite(v) and (v > bound.low if bound.low_open else v >= bound.low) \
        and v <= bound.high


def _training_config(name, value):
    from torch_ising.agents.training import TrainingConfig

    kwargs = {"env": "acrobot", "sizes": (1,), "n_agents": 1, "trials": 1, "sweeps": 1}
    kwargs[name] = (value,) if name == "sizes" else value
    TrainingConfig(**kwargs)


def _simulate(name, value):
    from torch_ising.lattice.correlations import simulate

    kwargs = {"size": 4, "sweeps": 5, "warmup": 0, "replicas": 1, "beta": 1.0}
    kwargs[name] = value
    simulate(**kwargs, quiet=True)


def _learn(name, value):
    from torch_ising.experiments.isolated_learning import learn_networks

    kwargs = {"sizes": (3,), "networks": 1, "steps": 1, "sweeps_per_unit": 2,
              "learning_rate": 0.01, "checkpoint_every": 1}
    kwargs[name] = (value,) if name == "sizes" else value
    with tempfile.TemporaryDirectory() as tmp:
        learn_networks(Path(tmp) / "run", **kwargs, progress=False, backend="torch")


def _heat(name, value):
    from torch_ising.experiments.heat_capacity import write_heat_capacity

    kwargs = {"betas": 2, "beta_min": 0.5, "beta_max": 2.0, "sweeps": 5, "warmup": 0}
    kwargs[name] = value
    with tempfile.TemporaryDirectory() as tmp:
        write_heat_capacity([_net(Path(tmp))], Path(tmp) / "hc.npz", **kwargs, progress=False,
                            backend="torch")


#: entry point -> (its call, {argument: (declaration, cheap limit)}, stubs of its compute)
API = {
    "TrainingConfig": (_training_config,
                       {"sizes": ("hidden", math.inf), "n_agents": ("agents", math.inf),
                        "trials": ("trials", math.inf), "sweeps": ("sweeps", math.inf),
                        "reset_every": ("reset-every", math.inf),
                        "learning_rate": ("learning-rate", math.inf), "beta": ("beta", math.inf)},
                       []),
    "simulate": (_simulate,
                 {"size": ("size", 8), "sweeps": ("sweeps", 50), "warmup": ("warmup", 50),
                  "replicas": ("replicas", 4), "beta": ("beta", math.inf)},
                 [("torch_ising.lattice.critical", "sample_lattice")]),
    "learn_networks": (_learn,
                       {"sizes": ("sizes", 5), "networks": ("networks", 3),
                        "steps": ("steps", 3), "sweeps_per_unit": ("sweeps-per-unit", 5),
                        "learning_rate": ("learning-rate", math.inf),
                        "checkpoint_every": ("checkpoint-every", math.inf)},
                       [("torch_ising.experiments.isolated_learning", "learn_shard")]),
    "write_heat_capacity": (_heat,
                            {"betas": ("betas", 4), "beta_min": ("beta-min", math.inf),
                             "beta_max": ("beta-max", math.inf), "sweeps": ("sweeps", 50),
                             "warmup": ("warmup", 50)},
                            [("torch_ising.experiments.heat_capacity", "run_shards")]),
}

API_CASES = [(entry, arg) for entry, (_, args, _) in API.items() for arg in args]


@pytest.mark.parametrize("entry,arg", API_CASES, ids=[f"{e}-{a}" for e, a in API_CASES])
def test_api_entry_points_across_and_beyond_the_bounds(entry, arg, monkeypatch):
    call, args, stubs = API[entry]
    name, cheap = args[arg]
    bound = BOUNDS[name]

    @SETTINGS
    @given(value=values())
    def check(value: Any) -> None:
        _CURRENT[0] = entry
        ok = value_inside(bound, value)
        stubbed = ok and not (math.isinf(cheap) or int(value) <= cheap)
        with monkeypatch.context() as m:
            m.setattr("torch_ising.runs.memory.machine_memory_bytes", lambda device=None:
                      MEMORY_BYTES)
            if stubbed:
                for module, attr in stubs:
                    def reached(*a, **k):
                        raise Reached()
                    m.setattr(f"{module}.{attr}", reached)
            with time_limit(CASE_LIMIT_S):
                try:
                    call(arg, value)
                except Reached:
                    event("inside: computation reached (stub)")
                    return
                except (ValueError, TypeError) as exc:   # InputError is a ValueError
                    event(f"{'inside' if ok else 'outside'}: refused")
                    text = str(exc)
                    if not ok:
                        assert arg in text or bound.flag in text, (entry, arg, value, text)
                    else:   # a preflight: memory or total work, naming what to change
                        assert re.search(r"--[a-z]|[a-z]_[a-z]", text) and \
                            ("memory" in text or "in all" in text or "diverged" in text
                             or "beta" in text), (entry, arg, value, text)
                    return
        event("inside: ran")
        assert ok, f"{entry}({arg}={value!r}) was accepted"

    check()
