"""Exceptions raised by mpr; the CLI prints them without a traceback and exits 1."""

from __future__ import annotations

from pathlib import Path


class MprError(Exception):
    """Base class of every error mpr reports to a user."""


class RegistryError(MprError):
    """An unknown component name, a duplicate registration or a bad setting."""


class RecipeError(MprError):
    """A recipe that cannot be read, merged or validated."""


class DatasetError(MprError):
    """A dataset file that is missing, truncated or malformed.

    The message always names the file and the problem.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class TrainingError(MprError):
    """Training cannot go on (NaN loss, missing checkpoint, ...)."""
