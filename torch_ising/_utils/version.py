"""The package's version: the one place it is written (``pyproject.toml`` reads it from here,
``torch_ising.__version__`` and ``torch-ising --version`` show it)."""

__all__ = ["__version__"]

__version__ = "0.2.0"
