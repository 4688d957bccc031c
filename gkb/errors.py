"""Errors gkb raises for bad input.

Every error carries a one-line message that names the input and the problem; the command
line prints it without a traceback (``hydra.verbose=true`` shows one) and exits non-zero.
"""

from __future__ import annotations


class GkbError(Exception):
    """Base of every error gkb reports to its user as one line."""

    exit_code = 2


class ConfigError(GkbError):
    """A configuration value is invalid (negative force, unknown name, ...)."""


class MeshError(GkbError):
    """A mesh is missing, unreadable, empty, non-finite, degenerate or not in metres."""


class MaterialError(GkbError):
    """A material name is not in the material table."""


class BackendError(GkbError):
    """A simulator backend is unknown, unavailable or failed."""


class DecompositionError(GkbError):
    """Convex decomposition of a mesh failed."""
