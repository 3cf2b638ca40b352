"""The errors of the checks made before a run computes anything (output folder, lock, memory).

One job: the exception hierarchy, kept apart so that [`torch_ising.runs.output_folder`][],
[`torch_ising.runs.folder_lock`][] and [`torch_ising.runs.memory`][] share it without importing each
other. Every one is an [`OutputGuardError`][], a ValueError, so the command line reports
it as bad input (exit status 2) and a caller can catch all preflight refusals at once.
"""

from __future__ import annotations

from typing import Any

from torch_ising._utils.validation import InputError

__all__ = ["OutputGuardError", "FolderLockedError", "SettingsConflictError", "ResourceError"]


class OutputGuardError(InputError):
    """An output folder cannot be used as asked; nothing has been computed or written.

    A ValueError so that the command line reports it as bad input (exit status 2).
    """


class FolderLockedError(OutputGuardError):
    """Another run holds the folder's lock."""


class SettingsConflictError(OutputGuardError):
    """A file the run would write was made by other settings (``differences`` lists them)."""

    def __init__(self, message: str, differences: list[tuple[str, Any, Any]] | None = None):
        super().__init__(message)
        self.differences = differences or []


class ResourceError(OutputGuardError):
    """The machine lacks the device or the memory the run needs."""
