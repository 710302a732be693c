"""Floor 0: what every other floor stands on, with no JAX and no sdsef package above it.

- :mod:`~sdsef.core.errors`: the error types (one line each, named after what is wrong);
- :mod:`~sdsef.core.modelfile`, :mod:`~sdsef.core.modelspec`: the model-file format and its
  validated record (the shapes, bounds and fields every reader checks);
- :mod:`~sdsef.core.potentials`, :mod:`~sdsef.core.posechart`: the registries the JAX model,
  the numpy runtime and the C export share (one formula, three forms);
- :mod:`~sdsef.core.rotations`, :mod:`~sdsef.core.normalization`, :mod:`~sdsef.core.region`,
  :mod:`~sdsef.core.integrators`: the mathematics that is not a model;
- :mod:`~sdsef.core.inputs`, :mod:`~sdsef.core.outputs`, :mod:`~sdsef.core.arrays`: untrusted
  files and numbers in, atomic files out; :mod:`~sdsef.core.progress`, :mod:`~sdsef.core.lazy`,
  :mod:`~sdsef.core.version`.

Importing it costs numpy and nothing of JAX.
"""

from sdsef.core.errors import ClusterError, ConfigError, DataError, ModelFileError, SdsefError, TrainingError
from sdsef.core.modelfile import read_model_file, write_model_file
from sdsef.core.modelspec import ModelSpec
from sdsef.core.normalization import Normalizer
from sdsef.core.potentials import POTENTIALS, Potential, get_potential
from sdsef.core.region import DataRegion

__all__ = [
    "POTENTIALS",
    "ClusterError",
    "ConfigError",
    "DataError",
    "DataRegion",
    "ModelFileError",
    "ModelSpec",
    "Normalizer",
    "Potential",
    "SdsefError",
    "TrainingError",
    "get_potential",
    "read_model_file",
    "write_model_file",
]
