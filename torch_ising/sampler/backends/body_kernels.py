"""The fused kernels of a body ([`KernelBody`][torch_ising.sampler.kernel_body.KernelBody]),
generated
and cached on disk.

numba caches neither closures nor functions taking other compiled functions as arguments
(checked with numba 0.68: a cache miss in every process), and a cached kernel does not see a
change in the functions it calls. So the kernels of a body are *generated*: the source of
``_sweep_kernels`` (the one-chain kernel) and of ``_lane_kernels`` (the lane kernel)
with their one marked import line ([`BODY_LINE`][], which imports no body,
``_no_body``) importing the body's ``step`` / ``sense`` / ``height`` instead. Everything
else, the random streams, thresholds, statistics, histograms and codes, is the library's
kernel code, so every body, built-in or a user's, runs exactly as that code says. The CUDA
kernel launches the generated chain function (``_cuda_kernels.sweep_kernel_for``).

The generated modules are written (atomically) to [`cache_folder`][] under the sha256 of
their text, the source of the body's functions, the source files of the library's kernel
modules and of the modules that define the body's functions, and the numba and Python
versions; numba's own cache (``cache=True``,
``__pycache__`` beside them) then keeps their machine code, so a second process loads a body's
kernel in about a second instead of compiling it for 30-50 s. A change in a module the body's
functions import from (other than their own) is not seen: delete the folder after changing
one. Functions that cannot be imported by module and qualified name (defined inside a
function, lambdas) or whose source cannot be read, or a cache folder that cannot be written,
fall back to kernels generated in memory and compiled once per process.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
import threading
import types
import warnings
from pathlib import Path
from typing import Any

from torch_ising._utils.io import write_text_atomic
from torch_ising.sampler import kernel_body
from torch_ising.sampler.kernel_body import KernelBody
from torch_ising.sampler.backends import _fastmath, _lane_kernels, _rng, _sweep_kernels

__all__ = ["BodyKernels", "body_kernels", "cache_folder", "BODY_LINE", "CACHE_ENV"]

#: the line of the kernel modules that imports the body's functions
BODY_LINE = ("from torch_ising.sampler.backends._no_body import body_height, body_sense, "
             "body_step  # BODY\n")
#: environment variable naming the cache folder (its ``kernels/`` subfolder is used)
CACHE_ENV = "TORCH_ISING_CACHE"
_ROLES = ("step", "sense", "height")
_PREFIX = "torch_ising_body_kernel_"

_LOCK = threading.RLock()
_BUILT: dict[int, tuple[KernelBody, BodyKernels]] = {}  # id(body) -> (body, kernels)
_WARNED: set[str] = set()


def cache_folder() -> Path:
    """Where the generated kernels live: ``$TORCH_ISING_CACHE/kernels``, else
    ``$XDG_CACHE_HOME/torch_ising/kernels``, else ``~/.cache/torch_ising/kernels``."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root).expanduser() / "kernels"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "torch_ising" / "kernels"


class BodyKernels:
    """The kernels of one body: ``run_kernel`` (one chain per thread, the signature of
    ``_sweep_kernels.run_kernel``), ``run_chain`` (what the CUDA kernel runs), ``run_lanes``
    (``_lane_kernels.run_lanes``'s signature); ``path``: the generated file of the one-chain
    kernel (None when generated in memory)."""

    def __init__(self, chain: types.ModuleType, lanes: types.ModuleType,
                 path: Path | None) -> None:
        self.run_kernel, self.run_chain = chain.run_kernel, chain.run_chain
        self.run_lanes = lanes.run_lanes
        self.path = path


def _importable(fn: Any) -> tuple[str, str] | None:
    """(module, qualified name) that import ``fn`` back, or None."""
    py = getattr(fn, "py_func", fn)
    module, qualname = getattr(py, "__module__", None), getattr(py, "__qualname__", "")
    if not module or "<" in qualname or module not in sys.modules:
        return None
    target: Any = sys.modules[module]
    for part in qualname.split("."):
        target = getattr(target, part, None)
    return (module, qualname) if target is fn else None


def _header(names: dict[str, tuple[str, str]]) -> str:
    """The lines binding body_step / body_sense / body_height to the body's functions."""
    lines = ["import functools as _functools",
             "import importlib as _importlib",
             "from numba import njit as _njit",
             "from numba.core.registry import CPUDispatcher as _Dispatcher", ""]
    for role in _ROLES:
        module, qualname = names[role]
        lines.append(f"_user_{role} = _functools.reduce(getattr, {qualname.split('.')!r}, "
                     f"_importlib.import_module({module!r}))")
        # plain functions are compiled here; @njit ones are used as they are
        lines.append(f"body_{role} = _user_{role} if isinstance(_user_{role}, _Dispatcher) "
                     f"else _njit(_user_{role})")
    return "\n".join(lines) + "\n"


def _template(module: types.ModuleType) -> str:
    text = Path(module.__file__).read_text()
    if text.count(BODY_LINE) != 1:
        raise RuntimeError(f"cannot generate a body kernel: {module.__name__} no longer has "
                           f"its body import line once ({BODY_LINE.strip()!r})")
    return text


def _source_files(body: KernelBody) -> list[bytes]:
    """What a cached kernel depends on besides its own text: the library's kernel modules and
    the modules that define the body's functions."""
    files = [Path(m.__file__) for m in (_sweep_kernels, _lane_kernels, _rng, _fastmath,
                                        kernel_body)]
    for role in _ROLES:
        fn = getattr(getattr(body, role), "py_func", getattr(body, role))
        try:
            files.append(Path(inspect.getsourcefile(fn) or ""))
        except TypeError:
            pass
    return [f.read_bytes() for f in dict.fromkeys(files) if f.is_file()]


def _function_sources(body: KernelBody) -> list[str] | None:
    """The source text of the body's three functions, or None when one has none to read (a
    notebook cell's function is read from IPython's history; a function made by exec has
    none): then nothing could tell a changed function from the cached one."""
    out = []
    for role in _ROLES:
        fn = getattr(getattr(body, role), "py_func", getattr(body, role))
        try:
            out.append(inspect.getsource(fn))
        except (OSError, TypeError):
            return None
    return out


def _load_file(path: Path, name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return module


def _bound(body: KernelBody) -> str:
    """The in-memory header: the body's functions are given to the module as globals."""
    return ("from numba import njit as _njit\n"
            "from numba.core.registry import CPUDispatcher as _Dispatcher\n" +
            "".join(f"body_{r} = _user_{r} if isinstance(_user_{r}, _Dispatcher) "
                    f"else _njit(_user_{r})\n" for r in _ROLES))


def _generate(body: KernelBody) -> BodyKernels:
    import numba
    templates = {"chain": _template(_sweep_kernels), "lanes": _template(_lane_kernels)}
    names = {role: _importable(getattr(body, role)) for role in _ROLES}
    sources = _function_sources(body)
    if all(names.values()) and sources is not None:
        header = _header(names)  # type: ignore[arg-type]
        texts = {k: t.replace(BODY_LINE, header) for k, t in templates.items()}
        digest = hashlib.sha256()
        for part in (texts["chain"], texts["lanes"], numba.__version__, sys.version, *sources):
            digest.update(part.encode())
        for content in _source_files(body):
            digest.update(content)
        key = digest.hexdigest()[:32]
        folder = cache_folder()
        try:
            folder.mkdir(parents=True, exist_ok=True)
            modules, path = {}, None
            for kind, text in texts.items():
                file = folder / f"{_PREFIX}{key}_{kind}.py"
                if not file.is_file() or file.read_text() != text:
                    write_text_atomic(file, text)
                name = f"{_PREFIX}{key}_{kind}"
                modules[kind] = sys.modules.get(name) or _load_file(file, name)
                path = path or file
            return BodyKernels(modules["chain"], modules["lanes"], path)
        except OSError as err:
            if str(folder) not in _WARNED:
                _WARNED.add(str(folder))
                warnings.warn(f"the kernel cache folder {folder} cannot be used ({err}); body "
                              f"kernels are compiled in every process (set {CACHE_ENV})",
                              RuntimeWarning, stacklevel=2)
    modules = {}
    for kind, text in templates.items():
        name = f"{_PREFIX}{id(body):x}_{kind}"
        text = text.replace(BODY_LINE, "")
        module = types.ModuleType(name)
        module.__dict__.update({f"_user_{r}": getattr(body, r) for r in _ROLES})
        exec(compile(_bound(body), f"<{name} header>", "exec"), module.__dict__)
        sys.modules[name] = module
        exec(compile(text.replace("cache=True", "cache=False"), f"<{name}>", "exec"),
             module.__dict__)
        modules[kind] = module
    return BodyKernels(modules["chain"], modules["lanes"], None)


def body_kernels(body: KernelBody) -> BodyKernels:
    """The kernels of ``body``, generated (or found in the cache folder) on first use in this
    process. Cheap after that: numba compiles (or loads) each kernel on its first call."""
    with _LOCK:
        hit = _BUILT.get(id(body))
        if hit is None or hit[0] is not body:
            hit = _BUILT[id(body)] = (body, _generate(body))
    return hit[1]
