"""The ``parerr`` command line (:func:`main`; the console script is :func:`run`)."""

from .main import main, run

__all__ = ["main", "run"]
