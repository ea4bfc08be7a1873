"""Errors of the dataset layer (grasp files, catalogs, dataset folders)."""

from __future__ import annotations

from qdgset.errors import QdgsetError


class DatasetError(QdgsetError, ValueError):
    """A grasp file, catalog or dataset folder that is missing, corrupt, inconsistent or in conflict."""
