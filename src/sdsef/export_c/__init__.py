"""Export a policy as self-contained C99: ``<name>_model.h`` and ``<name>_model.c``.

    >>> from sdsef.export_c import export_c
    >>> export_c("angle.sdsef", "firmware/", name="angle")
    [PosixPath('firmware/angle_model.h'), PosixPath('firmware/angle_model.c')]

The generated code needs only ``<math.h>`` and a C99 compiler; the weights are
embedded as ``static const double`` arrays printed with ``%.17g`` (exact round
trip), nothing is allocated on the heap and no global is written, so the
functions are reentrant. It computes the same field as :mod:`sdsef.runtime`
(to rounding, ~1e-15 relative, where both use the same tables or both sum the
features; ~1e-11 where only the runtime has a table), with the runtime policy's goal, speed factor and speed
limit baked in: export ``policy.with_goal(g).with_speed(k)`` to get those.

The C API (``<name>`` is the ``name`` argument, ``<NAME>`` its upper case)::

    int    <name>_velocity(const double *x, double *xdot);  /* xdot = f(x) */
    double <name>_potential(const double *x);               /* V(x) */
    int    <name>_step(double *x, double dt);               /* Euler, in place */
    int    <name>_step_rk4(double *x, double dt);           /* RK4, in place */

and, for a pose skill (a model file with a ``pose`` record, docs/design/pose.md), also::

    int <name>_pose_velocity(const double *p, const double *q, double *v, double *w);
    int <name>_pose_step(double *p, double *q, double dt);   /* in place */

(:mod:`sdsef.export_c.pose`: q is (w, x, y, z), w the world-frame angular velocity).
Every export also has the field modulated around obstacles passed at run time
(:mod:`sdsef.export_c.obstacles`, docs/design/obstacles.md)::

    int <name>_velocity_obstacles(const double *x, const <name>_obstacle *obs, int n_obs, double *xdot);
    int <name>_step_obstacles(double *x, const <name>_obstacle *obs, int n_obs, double dt);  /* + _step_rk4_obstacles */

The ``int`` functions return 0 on success, ``<NAME>_ERR_NONFINITE`` (1) when a
component of ``x`` is NaN or infinite, ``<NAME>_ERR_OVERFLOW`` (2) when ``x`` is
finite but the field overflows there (a state far outside the model's range) or
a step's stage or new state does, and, from the steps, ``<NAME>_ERR_DT`` (6) for a
``dt`` that is not a finite number > 0 (checked after ``x``): what
:class:`sdsef.runtime.RuntimePolicy` refuses, in its order. The obstacle
functions add ``<NAME>_ERR_OBSTACLE`` (3) and ``<NAME>_ERR_INSIDE`` (4), the pose
functions ``<NAME>_ERR_QUATERNION`` (5); every code has a value of its own
(:data:`sdsef.export_c.header.ERROR_CODES`). On an error ``<name>_velocity`` sets
``xdot`` to zeros, so that a control loop that ignores the code commands no
motion, and the steps leave ``x`` unchanged. ``<name>_potential`` returns NaN
for a non-finite ``x`` and inf where the flow overflows at a finite one.

Nothing in the input can inject code into the generated files: the files are
pure ASCII; free text (the ``source`` and the sdsef version in the header
comment) passes through :func:`comment_text`, which escapes everything but
printable ASCII and breaks up comment delimiters; ``name`` must be a C
identifier of at most 64 characters that is neither a C keyword nor starts
with ``_``; and every number is a finite ``%.17g`` literal (a model whose
weights, tables or derived values are not finite is refused with
:class:`~sdsef.core.errors.ModelFileError`, a non-finite speed factor or speed
limit with :class:`~sdsef.core.errors.ConfigError`). Both files are generated
before either is written, and written (each atomically) only once the folder
accepts them.

Layers whose conditioner has one input and a table in the runtime policy (every
layer of a 2-D model, half of a 3-D one; see :mod:`sdsef.runtime.chebyshev`) embed that
table and evaluate it the way the runtime's single-state path does: a cell
lookup and Horner's rule on one row, s, t and the Jacobian term together.
Other layers, states outside a table, and the speed α are summed over their
features: the angles θ = A z_a + b, then sin θ and cos θ together from one
range reduction and two polynomials (like :func:`sdsef.runtime.numerics.sincos`, accurate
to ~3e-16; the loop has no branches, so compilers vectorise it at ``-O2``).
Each layer keeps z_b, e^s and the Jacobian term for the backward sweep J⁻¹v,
which then costs a few multiply-adds per layer. The tables make the source
about 6× larger (1.4 MB for a K = 10, m = 200 2-D model) and a query ~8×
faster; export a policy loaded with ``tables=False`` (``sdsef export
--exact``) for the small, table-free source.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

from sdsef.core.charts import Chart, chart_of
from sdsef.core.errors import ConfigError, SdsefError
from sdsef.core.modelfile import atomic_write_files
from sdsef.export_c.arrays import check_model_finite, source_head
from sdsef.export_c.functions import field_functions
from sdsef.export_c.header import header_text
from sdsef.export_c.kernels import (
    c_table_degree,
    layer_backward_function,
    layer_forward_function,
    layer_kind,
    sincos_function,
)
from sdsef.export_c.literals import comment_text, finite
from sdsef.export_c.obstacles import obstacle_functions, obstacle_prototypes
from sdsef.export_c.pose import EMITTERS
from sdsef.runtime import CompiledModel, RuntimePolicy, RuntimePosePolicy, load

__all__ = ["comment_text", "export_c"]

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
MAX_NAME_LENGTH = 64
# Keywords of C89 to C23 (those of C11 on start with '_', which names may not anyway).
C_KEYWORDS = frozenset(
    """
    auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while alignas alignof bool constexpr false nullptr
    static_assert thread_local true typeof typeof_unqual
""".split()
)


def _shown(text) -> str:
    """``text`` for a one-line error message: as it is if printable, else its ASCII repr, cut at 200 characters."""
    text = os.fsdecode(text) if isinstance(text, (bytes, os.PathLike)) else str(text)
    if len(text) > 200:
        text = text[:200] + "..."
    return text if text.isprintable() else ascii(text)


def _reason(e: Exception) -> str:
    """The one-line reason of an OSError (its strerror) or of another exception."""
    reason = getattr(e, "strerror", None) or str(e) or type(e).__name__
    return " ".join(str(reason).split())


def _generate(model: CompiledModel, name: str, source: str) -> tuple[str, str]:
    """The texts of ``<name>_model.h`` and ``<name>_model.c`` (pure ASCII).

    ``name`` must have been checked (:func:`_check_name`); ``source`` may be
    any text. Raises ModelFileError (ConfigError for the speed factor and
    limit) naming any value that is not finite.
    """
    p, layers, speed, pot = name, model.layers, model.speed, model.potential
    check_model_finite(model)
    k = finite(model.speed_factor, "the speed factor", ConfigError)
    vmax = None if model.max_speed is None else finite(model.max_speed, "the speed limit", ConfigError)
    eps2 = finite(model.eps2, f"the {pot.name} epsilon squared") if pot.uses_epsilon else 0.0
    header = header_text(model, p, source, k, vmax)
    # One kernel per distinct size (ascending) or kind of layer (in the order of first use).
    sincos_sizes = sorted({L.n_features for L in layers} | ({speed.phases.shape[0]} if speed else set()))
    forward_kinds = dict.fromkeys((layer_kind(L), c_table_degree(L)) for L in layers)
    backward_kinds = dict.fromkeys(layer_kind(L)[:4] for L in layers)
    kernels = (
        [sincos_function(p, m) for m in sincos_sizes]
        + [layer_forward_function(p, kind, degree) for kind, degree in forward_kinds]
        + [layer_backward_function(p, *kind) for kind in backward_kinds]
    )
    body = [source_head(model, p, p.upper()), "\n", *(kernel + "\n" for kernel in kernels)]
    source_c = "".join([*body, field_functions(model, p, k, vmax, eps2), obstacle_functions(p, vmax)])
    return _with_declarations(header, obstacle_prototypes(p)), source_c


def _check_name(name) -> None:
    if not isinstance(name, str):
        raise ConfigError(f"name must be a string (a C identifier), got {type(name).__name__}")
    if len(name) > MAX_NAME_LENGTH:
        raise ConfigError(
            f"name must be at most {MAX_NAME_LENGTH} characters, got {len(name)}: {_shown(repr(name[:20]))}..."
        )
    if not _IDENT.match(name):
        raise ConfigError(
            f"name must be a C identifier (ASCII letters, digits and _, not starting with a digit), "
            f"got {_shown(repr(name))}"
        )
    if name.startswith("_"):
        raise ConfigError(
            f"name must not start with _ (C reserves such identifiers for the compiler and its library), got {name!r}"
        )
    if name in C_KEYWORDS:
        raise ConfigError(f"name must not be a C keyword, got {name!r}")


def export_c(
    model: str | os.PathLike | RuntimePolicy | RuntimePosePolicy | CompiledModel,
    outdir: str | os.PathLike,
    name: str = "sdsef",
    source: str = "",
) -> list[Path]:
    """Write ``outdir/<name>_model.h`` and ``outdir/<name>_model.c``; returns their paths.

    The C API and its error codes are in the module docstring (and the
    header's comment): ``int <name>_velocity(const double *x, double *xdot)``
    returns 0, ``<NAME>_ERR_NONFINITE`` (x not finite) or
    ``<NAME>_ERR_OVERFLOW`` (f(x) not finite), with ``xdot`` zero on an error;
    ``<name>_step`` / ``<name>_step_rk4`` return the same codes (OVERFLOW also for
    a step that overflows) and ``<NAME>_ERR_DT`` for a dt that is not finite and
    > 0, and leave x unchanged on an error; ``<name>_potential`` is NaN for a
    non-finite x.

    Args:
        model: a ``.sdsef`` file, a :class:`~sdsef.runtime.RuntimePolicy`
            (whose goal, speed factor and speed limit are exported) or its
            :attr:`~sdsef.runtime.RuntimePolicy.compiled` model, or a pose
            skill (a pose model file, a :class:`~sdsef.runtime.RuntimePosePolicy`),
            whose files also get ``<name>_pose_velocity`` and ``<name>_pose_step``
            (:mod:`sdsef.export_c.pose`) around its chart field.
        outdir: the folder to write to (created if missing). Both files are
            generated first and written only if that succeeds; each is
            written atomically (either the old one or the whole new one), and
            both are renamed into place together.
        name: the C prefix of every exported symbol and of the file names
            (``<name>_velocity``, ``<NAME>_DIM``): a C identifier of at most
            64 ASCII letters, digits and ``_``, not a C keyword and not
            starting with ``_``.
        source: where the model came from, for the header comment (default:
            the file name when ``model`` is a path). Any text: it is escaped
            to printable ASCII that cannot end the comment, and cut at 200
            characters (see :func:`comment_text`).

    Raises:
        ConfigError: a bad ``name``, ``source`` or ``outdir`` (a file, or a
            folder that cannot be created or written), or a non-finite speed
            factor or speed limit.
        ModelFileError: the model cannot be read, or holds (or its tables or
            derived values hold) values that are not finite.
    """
    _check_name(name)
    if source is None:
        source = ""
    elif isinstance(source, (bytes, os.PathLike)):
        source = os.fsdecode(source)
    if not isinstance(source, str):
        raise ConfigError(f"source must be text, got {type(source).__name__}")
    outdir, h_path, c_path = _output_paths(outdir, name)
    compiled, pose, source, where = _compiled(model, source)
    try:
        header, source_c = _generate(compiled, name, source)
        if pose is not None:
            header, source_c = _with_pose(header, source_c, name, *pose)
    except SdsefError as e:
        raise type(e)(f"{where}{e}") from None
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{_shown(outdir)}: cannot create the output folder ({_reason(e)})") from None
    try:
        atomic_write_files([(h_path, header.encode("ascii")), (c_path, source_c.encode("ascii"))])
    except OSError as e:
        raise ConfigError(f"{_shown(outdir)}: cannot write the C files there ({_reason(e)})") from None
    return [h_path, c_path]


def _output_paths(outdir, name: str) -> tuple[Path, Path, Path]:
    """``outdir`` and the two files' paths in it; ConfigError unless the folder (if there) could take them."""
    try:
        outdir = Path(outdir)
    except TypeError:
        raise ConfigError(f"outdir must be a path, got {type(outdir).__name__}") from None
    h_path = outdir / f"{name}_model.h"
    c_path = outdir / f"{name}_model.c"
    try:
        outdir_is_file = outdir.exists() and not outdir.is_dir()
        target_is_folder = [path for path in (h_path, c_path) if path.is_dir()]
    except (OSError, ValueError) as e:  # e.g. a name too long, or a NUL in it
        raise ConfigError(f"{_shown(outdir)}: cannot be used as the output folder ({_reason(e)})") from None
    if outdir_is_file:
        raise ConfigError(f"{_shown(outdir)}: is a file, not a folder")
    if target_is_folder:
        raise ConfigError(f"{_shown(target_is_folder[0])}: is a folder, not a file")
    return outdir, h_path, c_path


PoseParts = tuple[Chart, tuple[float, ...]]  # a pose skill's chart and goal quaternion (w, x, y, z)


def _compiled(model, source: str) -> tuple[CompiledModel, PoseParts | None, str, str]:
    """The compiled model to export, a pose skill's chart and goal quaternion (else None), the
    source to name (a file's name by default) and the errors' prefix.

    A file is loaded as the policy its chart calls for (:func:`sdsef.runtime.load`); a policy's
    parts are looked up by its chart's kind (:data:`_PARTS`).
    """
    where = ""
    if isinstance(model, (str, bytes, os.PathLike)):
        model_path = os.fsdecode(model)
        where, source = f"{_shown(model_path)}: ", source or Path(model_path).name
        model = load(model_path)
    if isinstance(model, CompiledModel):
        return model, None, source, where
    if not isinstance(model, (RuntimePolicy, RuntimePosePolicy)):
        raise ConfigError(
            "model must be a model file, a RuntimePolicy, a RuntimePosePolicy or a CompiledModel, "
            f"got {type(model).__name__}"
        )
    compiled, pose = _PARTS[chart_of(model).kind](model)
    return compiled, pose, source, where


def _pose_parts(pose: RuntimePosePolicy) -> tuple[CompiledModel, PoseParts]:
    if pose.max_linear_speed is not None or pose.max_angular_speed is not None:
        raise ConfigError("the C export has no pose speed limits (with_max_speed) yet; export the policy without them")
    return pose.policy.compiled, (pose.chart, tuple(float(c) for c in pose.goal_quaternion))


#: By chart kind: the compiled field of a runtime policy and its pose parts (None: a plain policy).
_PARTS: dict[str, Callable[..., tuple[CompiledModel, PoseParts | None]]] = {
    "position": lambda policy: (policy.compiled, None),
    "pose": _pose_parts,
}


def _with_pose(header: str, source_c: str, name: str, chart: Chart, goal_q: tuple[float, ...]) -> tuple[str, str]:
    """The two texts with a pose skill's declarations and functions added: the emitter its chart names."""
    if chart.c_emitter not in EMITTERS:
        raise ConfigError(f"the {chart.name} chart has no C export")
    prototypes, functions = EMITTERS[chart.c_emitter]
    return _with_declarations(header, prototypes(name)), source_c + functions(name, name.upper(), goal_q)


def _with_declarations(header: str, declarations: str) -> str:
    """``header`` with ``declarations`` added at the end of its ``extern "C"`` block."""
    closing = "\n#ifdef __cplusplus\n}"
    at = header.rindex(closing)
    return header[:at] + declarations + header[at:]
