"""The exported C policy compiled into a shared library and called from Python through :mod:`ctypes`.

    >>> from sdsef.export_c.library import CompiledPolicy
    >>> c = CompiledPolicy.build(sdsef.runtime.load("reach.sdsef"), "build/")
    >>> xdot = c.velocity(x)                          # the C code's f(x), one state [n]
    >>> x = c.step(x, 0.001, "rk4")                   # <name>_step_rk4 (dt > 0, finite)
    >>> avoiding = c.with_obstacles([Sphere(center, 0.05)])  # <name>_velocity_obstacles, same library

Every refusal is the runtime's own one-line error (the same checks before the call, and the
runtime's error for what the C code refuses: a field that overflows, a state inside an obstacle),
so that code written against :class:`~sdsef.runtime.RuntimePolicy` handles both alike.

The same code a controller links (:func:`~sdsef.export_c.export_c`, compiled with
``cc -O2 -std=c99 -shared -fPIC``; never ``-ffast-math``, the sin/cos code relies on IEEE
rounding), so that a simulation can close the loop through it. The goal is baked into the C
code, so :meth:`CompiledPolicy.with_goal` exports and compiles the moved policy anew (seconds:
do it before the control loop starts, as firmware would be built). Obstacles are not baked in:
:meth:`CompiledPolicy.with_obstacles` passes them to ``<name>_velocity_obstacles`` on every call,
as a controller would pass what its perception sees.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from sdsef.core.errors import SdsefError, positive_finite
from sdsef.export_c.header import ERROR_CODES
from sdsef.export_c.obstacles import c_obstacles, obstacle_struct
from sdsef.runtime.checks import as_states, check_method, real_array
from sdsef.runtime.obstacles import Obstacle
from sdsef.runtime.policy import RuntimePolicy

__all__ = ["CompiledPolicy", "c_compiler"]

_MEANING = {code: meaning for code, meaning in ERROR_CODES.values()}
# dlopen hands back the library already loaded from a path, however the file changed since.
_LOADED: set[str] = set()


def c_compiler() -> str:
    """``$CC``, else ``cc`` or ``gcc`` on PATH; SdsefError if there is none."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise SdsefError("no C compiler found (set CC, or install cc / gcc) to run the C policy")
    return cc


class CompiledPolicy:
    """A :class:`~sdsef.runtime.RuntimePolicy` exported as C and loaded with ctypes: ``velocity``, ``potential``.

    Build one with :meth:`build`. ``runtime`` is the policy it was exported from (its goal,
    speed factor and limit are the library's); its obstacles, if any
    (:meth:`RuntimePolicy.with_obstacles`), are the ones :meth:`velocity` passes to the C code.
    """

    def __init__(self, runtime: RuntimePolicy, library: Path, name: str):
        self.runtime = runtime
        self.library = Path(library)
        self.name = name
        self._folder = self.library.parent
        key = os.path.realpath(self.library)
        if key in _LOADED:
            raise SdsefError(f"{self.library} is loaded in this process already; build under another name")
        lib = ctypes.CDLL(key)
        _LOADED.add(key)
        vec = np.ctypeslib.ndpointer(np.float64, ndim=1, flags="C_CONTIGUOUS")
        self._velocity, self._potential = lib[f"{name}_velocity"], lib[f"{name}_potential"]
        self._velocity.argtypes, self._velocity.restype = [vec, vec], ctypes.c_int
        self._potential.argtypes, self._potential.restype = [vec], ctypes.c_double
        self._velocity_obstacles = lib[f"{name}_velocity_obstacles"]
        pointer = ctypes.POINTER(obstacle_struct(runtime.n_dim))
        self._velocity_obstacles.argtypes = [vec, pointer, ctypes.c_int, vec]
        self._velocity_obstacles.restype = ctypes.c_int
        self._steps = {}
        for method, suffix in (("euler", ""), ("rk4", "_rk4")):
            plain, avoiding = lib[f"{name}_step{suffix}"], lib[f"{name}_step{suffix}_obstacles"]
            plain.argtypes, plain.restype = [vec, ctypes.c_double], ctypes.c_int
            avoiding.argtypes, avoiding.restype = [vec, pointer, ctypes.c_int, ctypes.c_double], ctypes.c_int
            self._steps[method] = (plain, avoiding)
        self._obstacles = c_obstacles(runtime.obstacles, runtime.n_dim)
        self._lib = lib  # keeps the library loaded as long as the policy lives

    @classmethod
    def build(cls, runtime: RuntimePolicy, folder: str | os.PathLike, name: str = "sdsef") -> CompiledPolicy:
        """Export ``runtime`` to ``folder/<name>_model.{h,c}``, compile ``folder/lib<name>.so`` and load it."""
        from sdsef.export_c import export_c  # the package imports this module's neighbours, not this one

        folder = Path(folder)
        library = folder / f"lib{name}.so"
        if os.path.realpath(library) in _LOADED:
            raise SdsefError(f"{library} is loaded in this process already; build under another name")
        export_c(runtime, folder, name=name)
        source = folder / f"{name}_model.c"
        cmd = [c_compiler(), "-O2", "-std=c99", "-shared", "-fPIC", str(source), "-o", str(library), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise SdsefError(f"compiling {source} failed: {' '.join(done.stderr.split())[:300]}")
        return cls(runtime, library, name)

    @property
    def n_dim(self) -> int:
        return self.runtime.n_dim

    @property
    def goal(self) -> np.ndarray:
        return self.runtime.goal

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles :meth:`velocity` avoids (:meth:`with_obstacles`); empty for none."""
        return self.runtime.obstacles

    def velocity(self, x) -> np.ndarray:
        """ẋ = f(x) from the C code for one state ``[n]``, modulated around :attr:`obstacles` if any.

        ValueError where the C code reports an error: the error :meth:`RuntimePolicy.velocity
        <sdsef.runtime.RuntimePolicy.velocity>` raises there.
        """
        x = self._state(x)
        out = np.zeros(self.n_dim)
        if self._obstacles:
            code = self._velocity_obstacles(x, self._obstacles, len(self._obstacles), out)
        else:
            code = self._velocity(x, out)
        if code:
            raise self._refusal(code, "velocity", lambda: self.runtime.velocity(x))
        return out

    def step(self, x, dt: float, method: str = "euler") -> np.ndarray:
        """One Euler or RK4 step from one state ``[n]`` by the C code (``<name>_step``, ``_step_rk4``, or
        their ``_obstacles`` variants with :attr:`obstacles`), a new array.

        Refuses what :meth:`RuntimePolicy.step <sdsef.runtime.RuntimePolicy.step>` refuses (a dt
        that is not a finite number > 0, a bad state or method, a state inside an obstacle, a step
        that overflows), with its error.
        """
        x = self._state(x)
        dt = positive_finite(dt, "dt")
        check_method(method)
        new = x.copy()
        plain, avoiding = self._steps[method]
        code = avoiding(new, self._obstacles, len(self._obstacles), dt) if self._obstacles else plain(new, dt)
        if code:
            raise self._refusal(
                code, f"step{'_rk4' if method == 'rk4' else ''}", lambda: self.runtime.step(x, dt, method)
            )
        return new

    def _state(self, x) -> np.ndarray:
        """One state as the runtime checks it (real, finite), contiguous float64; ValueError otherwise."""
        a = real_array(x, "a state")
        if a.shape != (self.n_dim,):
            raise ValueError(f"the C policy takes one state of {self.n_dim} numbers, got shape {a.shape}")
        return np.ascontiguousarray(as_states(a, self.n_dim))

    def _refusal(self, code: int, function: str, runtime_call) -> Exception:
        """The runtime's error for the call the C code refused with ``code`` (run only on this error path).

        Where the runtime computes a result instead (the two disagree at the edge of overflow,
        say), a ValueError naming the C function and the code's meaning.
        """
        try:
            runtime_call()
        except (ValueError, SdsefError) as e:
            return e
        name = f"{self.name}_{function}{'_obstacles' if self._obstacles else ''}"
        return ValueError(f"{name} returned {code}: {_MEANING.get(code, 'an unknown error')}")

    def potential(self, x) -> float:
        """V(x) from the C code for one state ``[n]`` (checked as :meth:`velocity` checks it: C reads n doubles)."""
        return float(self._potential(self._state(x)))

    def with_obstacles(self, obstacles: list[Obstacle] | tuple[Obstacle, ...]) -> CompiledPolicy:
        """This policy avoiding ``obstacles`` (they replace any set before; ``[]`` for none): the same library.

        Checked as :meth:`RuntimePolicy.with_obstacles` checks them (ConfigError for one that
        contains the goal); the C code checks them again on every call. Nothing is compiled: the
        obstacles are passed to ``<name>_velocity_obstacles`` at each :meth:`velocity`.
        """
        runtime = self.runtime.with_obstacles(obstacles)
        new = object.__new__(CompiledPolicy)
        new.__dict__.update(self.__dict__)  # the loaded library and its function handles are shared
        new.runtime, new._obstacles = runtime, c_obstacles(runtime.obstacles, runtime.n_dim)
        return new

    def with_goal(self, goal, name: str | None = None) -> CompiledPolicy:
        """The policy moved to ``goal`` (:meth:`RuntimePolicy.with_goal`, rigid), exported and compiled anew."""
        return CompiledPolicy.build(self.runtime.with_goal(goal), self._folder, name or f"{self.name}_moved")

    def with_max_speed(self, max_speed: float | None, name: str | None = None) -> CompiledPolicy:
        """The policy with its speed clamped (:meth:`RuntimePolicy.with_max_speed`), exported and compiled anew."""
        return CompiledPolicy.build(self.runtime.with_max_speed(max_speed), self._folder, name or f"{self.name}_max")
