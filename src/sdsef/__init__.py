"""sdsef — globally stable motion policies from demonstrations (Euclideanizing Flows).

    import sdsef
    demos = sdsef.load_demos("lasa:Angle")
    policy = sdsef.fit(demos)
    print(sdsef.evaluate(policy, demos).rmse)
    sdsef.save(policy, "angle.sdsef")

This module is the façade: the names below are imported on first use, so that
``import sdsef.runtime`` (numpy-only inference) never pulls in JAX. The code
lives in packages stacked in floors, each importing only the floors below it
(``tests/test_layering.py`` holds the table, docs/design/architecture.md explains it):

0. :mod:`sdsef.core`: model-file format, specs, registries, rotations, errors (numpy);
1. :mod:`sdsef.data`, :mod:`sdsef.model` (JAX), :mod:`sdsef.runtime` (numpy);
2. :mod:`sdsef.export_c`, :mod:`sdsef.analysis` (metrics, evaluation, certificates);
3. :mod:`sdsef.training`, :mod:`sdsef.plot`;
4. :mod:`sdsef.parallel`, :mod:`sdsef.sim`; 5. :mod:`sdsef.bench`; 6. :mod:`sdsef.sweep`;
7. :mod:`sdsef.cli`.

Modules that version 0.1 kept at the top level (``sdsef.certificate``,
``sdsef.io``, ...) still import, as the very same module objects, with a
DeprecationWarning naming the new path (:data:`MOVED`); they go in 0.3.
"""

import importlib.abc
import importlib.machinery
import sys
import warnings
from importlib import import_module

from sdsef.core.lazy import lazy_exports
from sdsef.core.version import __version__ as __version__

_EXPORTS = {
    "Demonstrations": "sdsef.data",
    "PoseDemonstrations": "sdsef.data",
    "Normalizer": "sdsef.core.normalization",
    "LASA_SHAPES": "sdsef.data",
    "load_demos": "sdsef.data",
    "load_lasa": "sdsef.data",
    "ModelConfig": "sdsef.model.policy",
    "Policy": "sdsef.model.policy",
    "FitConfig": "sdsef.training",
    "TrainingResult": "sdsef.training",
    "fit": "sdsef.training",
    "train": "sdsef.training",
    "rollout": "sdsef.model.rollouts",
    "Evaluation": "sdsef.analysis.evaluation",
    "evaluate": "sdsef.analysis.skills",
    "check_convergence": "sdsef.analysis.stability",
    "PosePolicy": "sdsef.model.pose",
    "save": "sdsef.model.io",
    "load": "sdsef.model.io",
    "load_pose": "sdsef.model.io",
}

#: Version 0.1's module paths and where each module lives now.
MOVED = {
    "sdsef.errors": "sdsef.core.errors",
    "sdsef.inputs": "sdsef.core.inputs",
    "sdsef.outputs": "sdsef.core.outputs",
    "sdsef.progress": "sdsef.core.progress",
    "sdsef.integrators": "sdsef.core.integrators",
    "sdsef.rotations": "sdsef.core.rotations",
    "sdsef.posechart": "sdsef.core.posechart",
    "sdsef.normalization": "sdsef.core.normalization",
    "sdsef.modelspec": "sdsef.core.modelspec",
    "sdsef.modelfile": "sdsef.core.modelfile",
    "sdsef.region": "sdsef.core.region",
    "sdsef.model.potentials": "sdsef.core.potentials",
    "sdsef.rollouts": "sdsef.model.rollouts",
    "sdsef.pose": "sdsef.model.pose",
    "sdsef.io": "sdsef.model.io",
    "sdsef.chebyshev": "sdsef.runtime.chebyshev",
    "sdsef.metrics": "sdsef.analysis.metrics",
    "sdsef.evaluation": "sdsef.analysis.evaluation",
    "sdsef.stability": "sdsef.analysis.stability",
    "sdsef.certificate": "sdsef.analysis.certificate",
    "sdsef.pose_evaluation": "sdsef.analysis.pose_evaluation",
    "sdsef.pose_certificate": "sdsef.analysis.pose_certificate",
    "sdsef.synthetic": "sdsef.analysis.synthetic",
    "sdsef.plot_pose": "sdsef.plot.pose",
    "sdsef.executors": "sdsef.parallel.executors",
    "sdsef.cluster": "sdsef.parallel.cluster",
    "sdsef.fit_many": "sdsef.parallel.fits",
    "sdsef.obstacle_placement": "sdsef.sim.obstacle_placement",
}

__all__ = sorted([*_EXPORTS, "MOVED", "__version__"])


def _moved_module(old: str, stacklevel: int):
    """The module that ``old`` names now, imported, after a DeprecationWarning that says where it went."""
    warnings.warn(
        f"{old} moved to {MOVED[old]} in sdsef 0.2; the old path goes in 0.3",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )
    return import_module(MOVED[old])


class _MovedLoader(importlib.abc.Loader):
    """Loads an old path as the module itself (one object, so a monkeypatch on either path patches both)."""

    def create_module(self, spec):
        module = _moved_module(spec.name, stacklevel=2)  # importlib's own frames are skipped
        self._spec = module.__spec__  # the import system stamps the alias's spec on it; put the real one back
        return module

    def exec_module(self, module) -> None:
        module.__spec__ = self._spec


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(fullname, _MovedLoader())


if not any(isinstance(finder, _MovedFinder) for finder in sys.meta_path):
    sys.meta_path.insert(0, _MovedFinder())


_exported, __dir__ = lazy_exports(__name__, _EXPORTS)


def __getattr__(name: str):
    old = f"sdsef.{name}"
    if old in MOVED:  # ``from sdsef import io`` or ``sdsef.io``: alias it here, so the warning names the caller's line
        sys.modules[old] = module = sys.modules.get(old) or _moved_module(old, stacklevel=2)
        return module
    return _exported(name)
