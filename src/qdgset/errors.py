"""Exceptions that end in one clear message instead of a traceback."""


class QdgsetError(Exception):
    """An expected failure caused by the user's input or environment (printed, exit status 2)."""


class MeshError(QdgsetError, ValueError):
    """A mesh that cannot be loaded or used: empty, non-finite, degenerate, too large, not a mesh."""


class ConfigError(QdgsetError, ValueError):
    """A wrong argument, setting or configuration file."""
