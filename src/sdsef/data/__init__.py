"""Demonstration data: the container, its normalisation, and the loaders.

``load_demos(spec)`` is the one entry point: ``"lasa:NAME"`` for a LASA
handwriting shape, or a ``.npy`` / ``.npz`` / ``.csv`` file or a folder of CSV
files (formats in :mod:`sdsef.data.files`).
"""

from sdsef.data.demos import Demonstrations
from sdsef.data.files import load_demos
from sdsef.data.lasa import LASA_SHAPES, load_lasa
from sdsef.normalization import Normalizer

__all__ = ["LASA_SHAPES", "Demonstrations", "Normalizer", "load_demos", "load_lasa"]
