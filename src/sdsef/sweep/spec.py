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
is a :class:`~sdsef.core.errors.ConfigError` naming it, before any fit.

The file is hostile until checked, and nothing it holds is expanded before it
is bounded: it is read only if it is a regular file of at most 1 MiB; the
number of cells (data sets × seeds × the product of the grid lengths) is
counted from the lists' lengths and refused above :data:`MAX_CELLS` before a
single data set or setting is built, so parsing is linear in the file's size;
and every value of every cell is checked here, not in a worker minutes later:
numbers finite and at most :data:`MAX_MAGNITUDE` in size (whole numbers at
most :data:`MAX_WHOLE`), ``starts`` at most :data:`MAX_STARTS`, and every
cell's own configuration (its setting with its seed) built once, so that
:class:`~sdsef.training.FitConfig`'s ranges (of seeds, restarts, steps, ...)
refuse the spec at load, naming the value.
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

from sdsef.core.errors import ConfigError
from sdsef.core.inputs import read_regular

__all__ = [
    "MAX_CELLS",
    "MAX_MAGNITUDE",
    "MAX_STARTS",
    "MAX_WHOLE",
    "DataSet",
    "Setting",
    "SweepSpec",
    "load_spec",
    "parse_spec",
]

#: The most cells a spec may have (data sets × settings × seeds). A cell is a fit of
#: seconds to minutes: 10^4 of them are 28 core-hours at 10 s each (an hour on 32 workers),
#: a resumed run hashes every finished model again, and a bigger study is several sweeps.
#: It also bounds parsing: building a setting takes ~0.1 ms (10^4 settings: ~1 s).
MAX_CELLS = 10_000
#: The largest magnitude of a number in a spec: no field means anything beyond it, and
#: training computes in float32, where squares of larger values overflow.
MAX_MAGNITUDE = 1e12
#: The largest whole number a field may take: JAX counts steps in 32-bit integers.
MAX_WHOLE = 2**31 - 1
#: The most random starts of a cell's stability check (the library's own default is 1000).
MAX_STARTS = 10_000
_MAX_SPEC_BYTES = 1 << 20
_HUGE = 10**18
# A cell's files are named <data>_<setting>_seed<k>.failed.json: well under the 255 bytes of a file name.
_MAX_NAME = 100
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
    raw = read_regular(path, _MAX_SPEC_BYTES, error=ConfigError, what="sweep spec")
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
    except RecursionError:
        raise ConfigError(f"{path}: not valid TOML (arrays or tables nested too deeply)") from None
    except ValueError as e:  # TOMLDecodeError, and a whole number of more digits than Python converts
        raise ConfigError(f"{path}: not valid TOML ({' '.join(str(e).split())[:200]})") from None
    unknown = [k for k in doc if k not in _TOP_KEYS]
    if unknown:
        raise ConfigError(f"{path}: unknown key {_shown(unknown[0])}; a sweep spec has {', '.join(_TOP_KEYS)}")
    _check_size(doc, path)
    data = _data_sets(doc.get("data"), path)
    seeds = _seeds(doc.get("seeds", [0]), path)
    starts = doc.get("starts", 0)
    if isinstance(starts, bool) or not isinstance(starts, int) or not 0 <= starts <= MAX_STARTS:
        raise ConfigError(f"{path}: starts must be a whole number in 0..{MAX_STARTS}, got {_shown(starts)}")
    grids = _grids(doc, path)
    settings = _settings(grids, path)
    _check_cells(settings, seeds, path)
    varied = tuple(name for name, values in grids.items() if len(values) > 1)
    fixed = {name: values[0] for name, values in grids.items() if len(values) == 1}
    return SweepSpec(path, data, seeds, settings, varied, fixed, starts)


def _shown(value: Any) -> str:
    """``repr(value)``, cut short: a message quotes a value, never a megabyte of it."""
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def _check_size(doc: dict, path: Path) -> None:
    """ConfigError unless the spec has at most MAX_CELLS cells, counted from its lists' lengths alone.

    Runs before any data set or setting is built: a spec of 10^6 cells is
    refused in the time it takes to read its lists, not expanded first. A list
    that is empty or not a list counts 1 here; the checks after this one name it.
    """
    lengths = [len(v) if isinstance(v, list) else 1 for v in (doc.get("data"), doc.get("seeds", [0]))]
    for table in ("fit", "model"):
        entries = doc.get(table, {})
        if isinstance(entries, dict):
            lengths += [len(v) if isinstance(v, list) else 1 for v in entries.values()]
    size = 1
    for n in lengths:
        size *= max(n, 1)
        if size > _HUGE:  # the product of a file's thousand lists would itself be a huge number
            break
    if size > MAX_CELLS:
        count = str(size) if size <= _HUGE else f"more than {_HUGE:.0e}"
        raise ConfigError(f"{path}: {count} cells; a sweep may have at most {MAX_CELLS} (split it into several)")


def _check_cells(settings: tuple[Setting, ...], seeds: tuple[int, ...], path: Path) -> None:
    """Build every cell's FitConfig (its setting with its seed) once: its own rules, e.g. the seeds' range, now.

    At most MAX_CELLS configurations, ~20 µs each: a spec whose cell would
    fail in a worker (a seed JAX cannot take) is refused at load instead.
    """
    for setting in settings:
        for seed in seeds:
            try:
                replace(setting.config, seed=seed)
            except ConfigError as e:
                where = ", ".join(f"{k} = {_shown(v)}" for k, v in setting.values.items())
                raise ConfigError(f"{path}: seeds: {seed}{f' with {where}' if where else ''}: {str(e)[:200]}") from None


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
                f"{path}: data sets {_shown(found[data.name].spec)} and {_shown(data.spec)} share the name {data.name!r}; "
                "give one a name = ..."
            )
        found[data.name] = data
    return tuple(found.values())


def _data_set(entry: Any, where: str, folder: Path) -> DataSet:
    if isinstance(entry, str):
        entry = {"spec": entry}
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a data spec or a table with spec = ..., got {_shown(entry)}")
    unknown = [k for k in entry if k not in _DATA_KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown key {_shown(unknown[0])}; a data table has {', '.join(_DATA_KEYS)}")
    spec, dt, columns = entry.get("spec"), entry.get("dt"), entry.get("columns")
    if not isinstance(spec, str) or not spec or "\0" in spec:
        raise ConfigError(f"{where}: spec must be a non-empty string (of no NUL character)")
    if dt is not None:
        dt = _value(dt, (float,), f"{where}: dt")
        if not dt > 0:
            raise ConfigError(f"{where}: dt must be a number > 0, got {dt!r}")
    if columns is not None and not isinstance(columns, str):
        raise ConfigError(f'{where}: columns must be a string such as "0:3", got {_shown(columns)}')
    if not spec.startswith("lasa:"):
        try:
            spec = str((folder / spec).resolve())
        except (OSError, RuntimeError) as e:  # a name too long, a loop of links
            raise ConfigError(f"{where}: spec {_shown(spec)}: not a usable path ({e})") from None
    default = spec[len("lasa:") :] if spec.startswith("lasa:") else Path(spec).stem
    name = entry.get("name", re.sub(r"[^A-Za-z0-9_.\-]", "_", default))
    if not isinstance(name, str) or not _NAME.match(name) or len(name) > _MAX_NAME:
        raise ConfigError(
            f"{where}: name must be at most {_MAX_NAME} letters, digits, '_', '.' or '-', got {_shown(name)}"
        )
    return DataSet(name, spec, None if dt is None else float(dt), columns)


def _seeds(seeds: Any, path: Path) -> tuple[int, ...]:
    if not isinstance(seeds, list):
        raise ConfigError(f"{path}: seeds must be a list of whole numbers, e.g. seeds = [0, 1, 2]")
    if not seeds:
        raise ConfigError(f"{path}: seeds: empty grid (give at least one seed)")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_WHOLE:
            raise ConfigError(f"{path}: seeds: {_shown(s)} is not a whole number in 0..{MAX_WHOLE}")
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
    """``value`` as a field of ``types`` takes it; ConfigError for another type, a non-finite or absurd number."""
    if value == "none" and type(None) in types:
        return None
    if isinstance(value, bool):
        if bool in types:
            return value
    elif isinstance(value, int) and (int in types or float in types):
        if abs(value) > (MAX_WHOLE if int in types else MAX_MAGNITUDE):
            limit = MAX_WHOLE if int in types else f"{MAX_MAGNITUDE:g}"
            raise ConfigError(f"{where}: {_shown(value)} is out of range (at most {limit} in size)")
        return value if int in types else float(value)
    elif isinstance(value, float) and float in types:
        if not (math.isfinite(value) and abs(value) <= MAX_MAGNITUDE):
            raise ConfigError(f"{where}: {value!r} is not a finite number of size at most {MAX_MAGNITUDE:g}")
        return value
    elif isinstance(value, str) and str in types:
        return value
    names = " or ".join("none" if t is type(None) else t.__name__ for t in types)
    raise ConfigError(f"{where}: {_shown(value)} is not of type {names}")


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
                raise ConfigError(
                    f"{path}: [{table}] has no field {_shown(name)}; {cls.__name__} fields: {', '.join(types)}"
                )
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
            setting = ", ".join(f"{k} = {_shown(v)}" for k, v in shown.items())
            raise ConfigError(f"{path}: the setting {setting}: {str(e)[:200]}") from None
        config = replace(config, seed=0, progress=False)
        digest = hashlib.sha256(json.dumps(dataclasses.asdict(config), sort_keys=True).encode()).hexdigest()
        settings.append(Setting(f"s{digest[:8]}", {k: v for k, v in values.items() if len(grids[k]) > 1}, config))
    return tuple(settings)
