"""Error types for bad input: one line, ``file:line: message``, exit status 2 on the command line."""

from __future__ import annotations

from pathlib import Path


class KinrigError(Exception):
    """An error the CLI reports as one line (no traceback) with exit status 2."""


class InputError(KinrigError, ValueError):
    """A defect in an input file (puppet config, script, clip, targets, BVH …), located by file and line.

    ``str(err)`` is one line: ``path:line: message`` (``path: message`` when no line applies),
    which is what the CLI prints before exiting with status 2.
    """

    def __init__(self, path: str | Path, message: str, line: int | None = None) -> None:
        self.path = Path(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else f"{self.path}"
        super().__init__(f"{where}: {message}")


class BundleError(InputError):
    """A defect in a rig bundle (``skin.config`` and the files it names)."""


class BundleWarning(UserWarning):
    """Input that kinrig accepted after repairing it (for example weights it renormalised)."""
