"""The sweep specification: a TOML file of data sets, seeds and grids of ``FitConfig`` / ``ModelConfig`` fields.

::

    data = ["lasa:Angle", "lasa:CShape", {spec = "robot.npz", dt = 0.01, name = "reach"}]
    seeds = [0, 1, 2, 3, 4]
    starts = 0                       # random starts of a stability check per cell (0: none)

    [fit]                            # FitConfig fields; a list is a grid, a single value is fixed
    steps = [800, 1500]
    l2_penalty = 1e-3
    batch_size = ["none", 256]       # "none" is None, for the fields that take it

    [model]                          # ModelConfig fields
    n_layers = [4, 10]

The cells are data sets × settings × seeds, a setting being one point of the
grid (the product of every list, ``fit`` fields then ``model`` fields, in the
file's order). A data entry is a spec as ``sdsef fit`` takes it, or a table
with ``spec`` and optionally ``dt``, ``columns`` and ``name`` (the name in file
names and tables; default: the shape for ``lasa:NAME``, else the file's stem);
relative paths are relative to the spec file's folder. Anything the file gets
wrong (an unknown key or field, a value of the wrong type, an empty grid, a
setting :class:`~sdsef.training.FitConfig` refuses, two data sets of one name)
is a :class:`~sdsef.errors.ConfigError` naming it, before any fit.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import tomllib
import typing
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sdsef.errors import ConfigError

__all__ = ["MAX_CELLS", "DataSet", "Setting", "SweepSpec", "load_spec", "parse_spec"]

#: The most cells a spec may have (data sets × settings × seeds).
MAX_CELLS = 1_000_000
_MAX_SPEC_BYTES = 1 << 20
_TOP_KEYS = ("data", "seeds", "starts", "fit", "model")
_DATA_KEYS = ("spec", "dt", "columns", "name")
# Not grid fields: the seed has its own list, the model is the [model] table, bars are off on workers.
_NOT_FIT_FIELDS = ("model", "seed", "progress")
_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


@dataclass(frozen=True)
class DataSet:
    """One data set of a sweep: how to load it (:func:`sdsef.data.load_demos`) and its name."""

    name: str
    spec: str
    dt: float | None = None
    columns: str | None = None

    def source(self) -> dict:
        """The ``source`` record a model file keeps (``{"spec", "dt", "columns"}``)."""
        return {"spec": self.spec, "dt": self.dt, "columns": self.columns}


@dataclass(frozen=True)
class Setting:
    """One point of the grid: the values of the fields that vary, and the whole configuration (seed 0).

    ``id`` is ``s`` and 8 hex digits of the configuration's SHA-256: the same
    setting has the same id whatever else the grid holds, so that a spec grown
    by one value still finds the cells it already has.
    """

    id: str
    values: dict[str, Any]
    config: Any  # FitConfig, seed 0, progress off


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep: ``data`` × ``settings`` × ``seeds``; ``varied`` names the grid fields with several values."""

    path: Path
    data: tuple[DataSet, ...]
    seeds: tuple[int, ...]
    settings: tuple[Setting, ...]
    varied: tuple[str, ...]
    fixed: dict[str, Any]
    starts: int = 0

    @property
    def n_cells(self) -> int:
        return len(self.data) * len(self.settings) * len(self.seeds)


def load_spec(path: str | os.PathLike) -> SweepSpec:
    """Read and check the sweep file ``path`` (see the module docstring)."""
    path = Path(path)
    try:
        if path.stat().st_size > _MAX_SPEC_BYTES:
            raise ConfigError(f"{path}: a sweep spec of more than {_MAX_SPEC_BYTES} bytes")
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read the sweep spec ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: the sweep spec is not UTF-8 text") from None
    return parse_spec(text, path)


def parse_spec(text: str, path: str | os.PathLike = "sweep.toml") -> SweepSpec:
    """The :class:`SweepSpec` of TOML ``text``; relative data paths are relative to ``path``'s folder."""
    path = Path(path)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({' '.join(str(e).split())})") from None
    unknown = [k for k in doc if k not in _TOP_KEYS]
    if unknown:
        raise ConfigError(f"{path}: unknown key {unknown[0]!r}; a sweep spec has {', '.join(_TOP_KEYS)}")
    data = _data_sets(doc.get("data"), path)
    seeds = _seeds(doc.get("seeds", [0]), path)
    starts = doc.get("starts", 0)
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 0:
        raise ConfigError(f"{path}: starts must be a whole number >= 0, got {starts!r}")
    grids = _grids(doc, path)
    size = len(data) * len(seeds) * math.prod(len(v) for v in grids.values())
    if size > MAX_CELLS:
        raise ConfigError(f"{path}: {size} cells; a sweep may have at most {MAX_CELLS}")
    settings = _settings(grids, path)
    varied = tuple(name for name, values in grids.items() if len(values) > 1)
    fixed = {name: values[0] for name, values in grids.items() if len(values) == 1}
    return SweepSpec(path, data, seeds, settings, varied, fixed, starts)


def _data_sets(entries: Any, path: Path) -> tuple[DataSet, ...]:
    if entries is None:
        raise ConfigError(f'{path}: no data: give data = ["lasa:Angle", "demos.npz", ...]')
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: data must be a non-empty list of data specs or tables")
    found: dict[str, DataSet] = {}
    for i, entry in enumerate(entries):
        data = _data_set(entry, f"{path}: data[{i}]", path.parent)
        if data.name in found:
            raise ConfigError(
                f"{path}: data sets {found[data.name].spec} and {data.spec} share the name {data.name!r}; "
                "give one a name = ..."
            )
        found[data.name] = data
    return tuple(found.values())


def _data_set(entry: Any, where: str, folder: Path) -> DataSet:
    if isinstance(entry, str):
        entry = {"spec": entry}
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a data spec or a table with spec = ..., got {entry!r}")
    unknown = [k for k in entry if k not in _DATA_KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; a data table has {', '.join(_DATA_KEYS)}")
    spec, dt, columns = entry.get("spec"), entry.get("dt"), entry.get("columns")
    if not isinstance(spec, str) or not spec:
        raise ConfigError(f"{where}: spec must be a non-empty string")
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, int | float) or not dt > 0):
        raise ConfigError(f"{where}: dt must be a number > 0, got {dt!r}")
    if columns is not None and not isinstance(columns, str):
        raise ConfigError(f'{where}: columns must be a string such as "0:3", got {columns!r}')
    if not spec.startswith("lasa:"):
        spec = str((folder / spec).resolve())
    default = spec[len("lasa:") :] if spec.startswith("lasa:") else Path(spec).stem
    name = entry.get("name", re.sub(r"[^A-Za-z0-9_.\-]", "_", default))
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(f"{where}: name must be letters, digits, '_', '.' or '-', got {name!r}")
    return DataSet(name, spec, None if dt is None else float(dt), columns)


def _seeds(seeds: Any, path: Path) -> tuple[int, ...]:
    if not isinstance(seeds, list):
        raise ConfigError(f"{path}: seeds must be a list of whole numbers, e.g. seeds = [0, 1, 2]")
    if not seeds:
        raise ConfigError(f"{path}: seeds: empty grid (give at least one seed)")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ConfigError(f"{path}: seeds: {s!r} is not a whole number >= 0")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"{path}: seeds: a seed is given twice")
    return tuple(seeds)


def _field_types(cls: type, skip: tuple[str, ...]) -> dict[str, tuple[type, ...]]:
    """``{field: the types it takes}`` of a configuration dataclass."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.name not in skip:
            hint = hints[f.name]
            out[f.name] = typing.get_args(hint) if typing.get_origin(hint) is not None else (hint,)
    return out


def _value(value: Any, types: tuple[type, ...], where: str) -> Any:
    if value == "none" and type(None) in types:
        return None
    if isinstance(value, bool):
        if bool in types:
            return value
    elif isinstance(value, int) and int in types:
        return value
    elif isinstance(value, int | float) and float in types:
        return float(value)
    elif isinstance(value, str) and str in types:
        return value
    names = " or ".join("none" if t is type(None) else t.__name__ for t in types)
    raise ConfigError(f"{where}: {value!r} is not of type {names}")


def _grids(doc: dict, path: Path) -> dict[str, list]:
    """``{field: its values}`` for every field the [fit] and [model] tables set, in the file's order."""
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig

    grids: dict[str, list] = {}
    for table, cls, skip in (("fit", FitConfig, _NOT_FIT_FIELDS), ("model", ModelConfig, ())):
        entries = doc.get(table, {})
        if not isinstance(entries, dict):
            raise ConfigError(f"{path}: {table} must be a table ([{table}])")
        types = _field_types(cls, skip)
        for name, values in entries.items():
            if name not in types:
                raise ConfigError(f"{path}: [{table}] has no field {name!r}; {cls.__name__} fields: {', '.join(types)}")
            values = values if isinstance(values, list) else [values]
            if not values:
                raise ConfigError(f"{path}: [{table}] {name}: empty grid (give at least one value)")
            grids[name] = [_value(v, types[name], f"{path}: [{table}] {name}") for v in values]
            if len({json.dumps(v) for v in grids[name]}) != len(values):
                raise ConfigError(f"{path}: [{table}] {name}: a value is given twice")
    return grids


def _settings(grids: dict[str, list], path: Path) -> tuple[Setting, ...]:
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig

    model_fields = {f.name for f in dataclasses.fields(ModelConfig)}
    names = list(grids)
    settings = []
    for point in itertools.product(*(grids[n] for n in names)):
        values = dict(zip(names, point))
        try:
            model = ModelConfig(**{k: v for k, v in values.items() if k in model_fields})
            config = FitConfig(model=model, **{k: v for k, v in values.items() if k not in model_fields})
        except ConfigError as e:
            shown = {k: v for k, v in values.items() if len(grids[k]) > 1} or values
            setting = ", ".join(f"{k} = {v!r}" for k, v in shown.items())
            raise ConfigError(f"{path}: the setting {setting}: {e}") from None
        config = replace(config, seed=0, progress=False)
        digest = hashlib.sha256(json.dumps(dataclasses.asdict(config), sort_keys=True).encode()).hexdigest()
        settings.append(Setting(f"s{digest[:8]}", {k: v for k, v in values.items() if len(grids[k]) > 1}, config))
    return tuple(settings)
