"""One coupling layer of the flow ψ, arranged for evaluation: its numbers, its table and its math together.

A layer splits the state z ∈ Rⁿ into the conditioner's inputs z_a = z[a0:a1] (d of
them) and the coordinates it updates, z_b = z[b0:b1] (n_b = n − d), and maps

    y_a = z_a,    y_b = z_b ⊙ exp(s(z_a)) + t(z_a),

with s and t linear in m random Fourier features of z_a,

    [s; t](u) = [W_s; W_t] φ(u),    φ_j(u) = √(2/m) cos(a_j·u + b_j),    θ = A u + b.

Its Jacobian is block lower triangular,

    J = [[I, 0], [diag(z_b ⊙ e^s) ∂s/∂z_a + ∂t/∂z_a, diag(e^s)]],    log|det J| = Σ_k s_k(z_a),

so the layer is invertible for any weights (e^s > 0), and J⁻¹ is as cheap as J. The field
needs J_ψ⁻¹ v = J_1⁻¹ ⋯ J_K⁻¹ v (never the log-det, which only a density needs, nor ψ⁻¹,
which no runtime path evaluates): with M = [M_s; M_t] = −∂(s, t)/∂z_a = [W_s; W_t] diag(sin θ) A
(√(2/m) folded into W),

    (J⁻¹ v)_a = v_a,    (J⁻¹ v)_b = (v_b + M_t v_a) ⊘ e^s + z_b ⊙ (M_s v_a).

:meth:`RuntimeCoupling.forward_one` and :meth:`~RuntimeCoupling.forward_batch` therefore
return, beside y, what that solve reads ("kept": z_b, e^s and M), and
:meth:`~RuntimeCoupling.solve_one` / :meth:`~RuntimeCoupling.solve_batch` apply J⁻¹ from it
at a few multiply-adds per layer, with no feature evaluated twice.

The conditioner u ↦ [s, t, M] is evaluated three ways, each where it is fastest:

- one state on Python floats around m-sized numpy products (θ, then ``[W_s; W_t] cos θ``
  and ``([W_s; W_t] ⊗ A) sin θ``, each a matrix with contiguous rows times a vector, so
  that the layer's arrays are read once: ten layers' arrays do not stay in a core's cache
  between queries), because one numpy call on a small vector costs more than the
  arithmetic in it;
- a batch in whole arrays, sin θ and cos θ from one range reduction
  (:func:`~sdsef.runtime.numerics.sincos`);
- where the conditioner has one or two inputs and :meth:`~RuntimeCoupling.with_table` gave
  it one, a piecewise Chebyshev table (:mod:`sdsef.runtime.chebyshev`) of all of [s, t, M]
  over a box: a cell lookup and (D + 1)^d multiply-adds per output instead of m sines and
  cosines. Its a priori error is 1e-14 · max(1, Σ_j |w_j|) per output; the single-state
  path of a layer with one input and one output coordinate (d = n_b = 1: every layer of
  a 2-D model) reads each cell in powers of τ (Horner's rule on floats, a further
  ~1e-13 relative). States outside the box (or not finite) fall back to the exact
  sums, per state, so a table changes the field by at most those bounds and nowhere
  else. Without a table the layer is exact everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from math import exp
from operator import mul

import numpy as np

from sdsef.core.modelspec import LayerSpec
from sdsef.runtime.chebyshev import FeatureTable, evaluate, evaluate_one, tabulate
from sdsef.runtime.numerics import TAME, frozen, sincos

__all__ = ["RuntimeCoupling"]


@dataclass(frozen=True, slots=True, eq=False)
class RuntimeCoupling:
    """One coupling layer: z_b ← z_b ⊙ exp(s(z_a)) + t(z_a), z_a = z[a0:a1], z_b = z[b0:b1] (see the module).

    Built by :meth:`compile` from a file's :class:`~sdsef.core.modelspec.LayerSpec`, its
    weights times the feature amplitude √(2/m); :meth:`with_table` gives the same layer
    with a table. Immutable and shared by every policy derived from one model. The arrays
    are laid out once per code path (d-fold copies for the Jacobian term), since
    rearranging them per query would cost more than the query.
    """

    a0: int
    a1: int
    b0: int
    b1: int
    frequencies: np.ndarray  # A [m, d]
    phases: np.ndarray  # b [m]
    scale_weights: np.ndarray  # √(2/m)·W_s [n_b, m]
    shift_weights: np.ndarray  # √(2/m)·W_t [n_b, m]
    # single-state path
    angle_matrix: np.ndarray  # [m] (d = 1) or [m, d + 1] (bias column last)
    angle_bias: np.ndarray | None  # [m] (d = 1), else None
    weights: np.ndarray  # [W_s; W_t] [2 n_b, m]
    contracted: np.ndarray  # [W_s; W_t] ⊗ A [2 n_b d, m]: row k·d + i is W_k ⊙ A[:, i]
    # batch path
    frequencies_t: np.ndarray  # Aᵀ [d, m]
    weights_t: np.ndarray  # [W_s; W_t]ᵀ [m, 2 n_b]
    contracted_t: np.ndarray  # ([W_s; W_t] ⊗ A)ᵀ [m, 2 n_b d]
    angle_bound: float  # max_j Σ_i |A_ji|: |θ| <= angle_bound·max|z_a| + phase_bound
    phase_bound: float
    # [s, t, −∂s/∂z_a, −∂t/∂z_a] tabulated over a box of z_a, or None (exact sums only)
    table: FeatureTable | None = None
    # Derived from ``table`` where d = n_b = 1 (every layer of a 2-D model): (a0, b0, lo, cells per unit
    # length, cells, monomials), all the single-state path reads, in one tuple (one attribute lookup
    # per layer and query, on Python floats alone); else None.
    horner: tuple[int, int, float, float, int, tuple] | None = field(init=False, repr=False)

    def __post_init__(self):
        t, horner = self.table, None
        if t is not None and t.monomials is not None and self.a1 - self.a0 == 1 and self.b1 - self.b0 == 1:
            horner = (self.a0, self.b0, t.lo[0], t.inv_width, t.cells[0], t.monomials)
        object.__setattr__(self, "horner", horner)

    @classmethod
    def compile(cls, n_dim: int, spec: LayerSpec) -> RuntimeCoupling:
        """The layer of the file, arranged for both code paths, without a table."""
        split, A, b = spec.split, spec.frequencies, spec.phases
        a0, a1, b0, b1 = (split, n_dim, 0, split) if spec.flip else (0, split, split, n_dim)
        d, nb = a1 - a0, b1 - b0
        m = b.shape[0]
        amp = math.sqrt(2.0 / m)
        Ws, Wt = amp * spec.scale_weights, amp * spec.shift_weights
        W = np.concatenate([Ws, Wt])  # [2nb, m]
        # contracted[k, i, j] = W[k, j]·A[j, i]: M = [W_s; W_t] diag(sin θ) A, row by row.
        contracted = (W[:, None, :] * A.T[None, :, :]).reshape(2 * nb * d, m)
        if d == 1:
            angle_matrix, angle_bias = A[:, 0], b
        else:
            angle_matrix, angle_bias = np.concatenate([A, b[:, None]], axis=1), None
        return cls(
            a0,
            a1,
            b0,
            b1,
            frequencies=frozen(A),
            phases=frozen(b),
            scale_weights=frozen(Ws),
            shift_weights=frozen(Wt),
            angle_matrix=frozen(angle_matrix),
            angle_bias=None if angle_bias is None else frozen(angle_bias),
            weights=frozen(W),
            contracted=frozen(contracted),
            frequencies_t=frozen(A.T),
            weights_t=frozen(W.T),
            contracted_t=frozen(contracted.T),
            angle_bound=float(np.abs(A).sum(axis=1).max()),
            phase_bound=float(np.abs(b).max()),
        )

    def with_table(self, lo: np.ndarray, hi: np.ndarray) -> RuntimeCoupling:
        """This layer with [s, t, M] tabulated on the box [lo, hi] of z_a (d = 1 or 2), exact outside it."""
        table = tabulate(self.weights_t.T, self.frequencies, self.phases, lo, hi, derivatives=True)
        return replace(self, table=table)

    @property
    def n_cond(self) -> int:
        """d, the conditioner's inputs."""
        return self.a1 - self.a0

    @property
    def n_upd(self) -> int:
        """n_b, the coordinates the layer updates."""
        return self.b1 - self.b0

    @property
    def n_features(self) -> int:
        """m."""
        return self.phases.shape[0]

    # -- the conditioner ---------------------------------------------------------
    def exact_batch(self, Za: np.ndarray) -> np.ndarray:
        """[s, t, M] of the rows of ``Za`` ``[B, d]`` from the m features: ``[B, 2 n_b (1 + d)]``, M row-major."""
        th = Za * self.frequencies_t[0] if self.a1 - self.a0 == 1 else Za @ self.frequencies_t
        th += self.phases
        sn, cs = sincos(th, bound=self.angle_bound * float(np.abs(Za).max(initial=0.0)) + self.phase_bound)
        return np.concatenate([cs @ self.weights_t, sn @ self.contracted_t], axis=1)

    def conditioner_batch(self, Za: np.ndarray) -> np.ndarray:
        """[s, t, M] of a batch: from the table where it covers a row, else exact."""
        if self.table is None:
            return self.exact_batch(Za)
        out, inside = evaluate(self.table, Za)
        if not inside.all():
            outside = ~inside
            out[outside] = self.exact_batch(Za[outside])
        return out

    def exact_one(self, za: list) -> tuple[np.ndarray, np.ndarray]:
        """``([s, t], M)`` at one state ``za`` (a list) from the m features, as flat arrays (M row-major)."""
        if not sum(map(abs, za)) < TAME:
            with np.errstate(all="ignore"):
                return self._features_one(za)
        return self._features_one(za)

    def _features_one(self, za: list) -> tuple[np.ndarray, np.ndarray]:
        if self.angle_bias is not None:
            th = self.angle_matrix * za[0]
            th += self.angle_bias
        else:
            th = np.dot(self.angle_matrix, za + [1.0])
        return np.dot(self.weights, np.cos(th)), np.dot(self.contracted, np.sin(th))

    def conditioner_one(self, za: list) -> tuple[list, list | np.ndarray]:
        """``([s, t], M)`` at one state: from the table if it covers ``za`` (M a flat list), else exact.

        Exact, M stays a numpy array ``[2 n_b, d]``, so that :meth:`solve_one`'s M v_a is one
        ``np.dot`` rather than 2 n_b sums of d products on floats.
        """
        if self.table is not None:
            r = evaluate_one(self.table, za)
            if r is not None:
                k = 2 * (self.b1 - self.b0)
                return r[:k], r[k:]
        st, M = self.exact_one(za)
        return st.tolist(), M.reshape(-1, self.a1 - self.a0)

    # -- one state, on Python floats ---------------------------------------------
    def forward_one(self, z: list) -> tuple:
        """Apply the layer to the state ``z`` (a list, updated in place); returns what :meth:`solve_one` reads.

        Where d = n_b = 1 with a table (:attr:`horner`), on Python floats alone: the cell's
        row of s, t, M_s and M_t by Horner's rule in τ ∈ [−1, 1], kept as four floats.
        """
        h = self.horner
        if h is not None:
            a0, b0, lo, inv, cells, monomials = h
            u = z[a0]
            q = (u - lo) * inv
            if 0.0 <= q < cells:
                i = int(q)
                t = 2.0 * (q - i) - 1.0
                rows = iter(monomials[i])
                s, sh, ms, mt = next(rows)
                for c0, c1, c2, c3 in rows:
                    s = s * t + c0
                    sh = sh * t + c1
                    ms = ms * t + c2
                    mt = mt * t + c3
            else:
                st, M = self.exact_one([u])
                s, sh = st.tolist()
                ms, mt = M.tolist()
            zb = z[b0]
            e = exp(s)
            z[b0] = zb * e + sh
            return zb, e, ms, mt
        b0, b1 = self.b0, self.b1
        st, M = self.conditioner_one(z[self.a0 : self.a1])
        nb = b1 - b0
        zb = z[b0:b1]
        e = list(map(exp, st[:nb]))
        z[b0:b1] = [zj * ej + tj for zj, ej, tj in zip(zb, e, st[nb:])]
        return zb, e, M

    def solve_one(self, v: list, kept: tuple) -> None:
        """v ← J⁻¹ v (a list, in place) at the state ``kept`` was returned for by :meth:`forward_one`."""
        h = self.horner
        if h is not None:
            zb, e, ms, mt = kept
            a0, b0 = h[0], h[1]
            va = v[a0]
            v[b0] = (v[b0] + mt * va) / e + zb * (ms * va)
            return
        zb, e, M = kept
        b0, b1, d = self.b0, self.b1, self.a1 - self.a0
        nb = b1 - b0
        if type(M) is not list:  # [2 n_b, d] from the exact sums
            va = v[self.a0 : self.a1]
            if sum(map(abs, va)) < TAME:
                q = np.dot(M, va).tolist()
            else:  # inf or NaN from an overflow: the caller checks the result
                with np.errstate(all="ignore"):
                    q = np.dot(M, va).tolist()
        elif d == 1:
            va = v[self.a0]
            q = [mk * va for mk in M]
        else:
            va = v[self.a0 : self.a1]
            q = [sum(map(mul, M[k * d : (k + 1) * d], va)) for k in range(2 * nb)]
        v[b0:b1] = [(vj + qt) / ej + zj * qs for vj, qt, ej, zj, qs in zip(v[b0:b1], q[nb:], e, zb, q[:nb])]

    # -- batches ----------------------------------------------------------------
    def forward_batch(self, Z: np.ndarray) -> tuple[np.ndarray, tuple]:
        """The layer on the rows of ``Z`` ``[B, n]``: the new states and what :meth:`solve_batch` reads, (z_b, e^s, M)."""
        r = self.conditioner_batch(Z[:, self.a0 : self.a1])
        nb = self.b1 - self.b0
        e = np.exp(r[:, :nb])
        zb = Z[:, self.b0 : self.b1]
        out = Z.copy()
        out[:, self.b0 : self.b1] = zb * e + r[:, nb : 2 * nb]
        return out, (zb, e, r[:, 2 * nb :])

    def solve_batch(self, V: np.ndarray, kept: tuple) -> np.ndarray:
        """J⁻¹ v for each row of ``V`` ``[B, n]``, at the states ``kept`` was returned for by :meth:`forward_batch`."""
        zb, e, M = kept
        nb, d = self.b1 - self.b0, self.a1 - self.a0
        va = V[:, self.a0 : self.a1]
        if d == 1:
            q = M * va
        else:
            q = np.einsum("bki,bi->bk", M.reshape(-1, 2 * nb, d), va)
        V = V.copy()
        V[:, self.b0 : self.b1] = (V[:, self.b0 : self.b1] + q[:, nb:]) / e + zb * q[:, :nb]
        return V
