"""The quaternion toolkit of pose skills (:mod:`sdsef.core.rotations`): algebra, Gibbs chart, averages, rates.

The angular-velocity conventions are checked against finite differences of quaternions along a
smooth trajectory built without the module: the world-frame formula (sdsef's, q̇ = ½ ω ⊗ q)
and the formula issue 15 quotes, ġ = ½ (I + [g]× + g gᵀ) ω, which holds for the body frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdsef.core import rotations as rot

SETTINGS = settings(max_examples=40, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def axis_angle(axis, angle):
    """(cos θ/2, sin θ/2 n) for axes ``[..., 3]`` and angles ``[...]``, written out independently of the module."""
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def random_rotations(rng, n, max_angle=np.pi - 1e-6):
    """Rotations by angles up to ``max_angle`` (the end points included) about random axes, w ≥ 0."""
    angles = rng.uniform(0.0, max_angle, n)
    angles[:3] = [0.0, 1e-9, max_angle]
    return axis_angle(rng.normal(size=(n, 3)), angles), angles


def skew(g):
    x, y, z = g
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


# --- algebra -----------------------------------------------------------------------------------


@SETTINGS
@given(seed=seeds)
def test_product_composes_rotations_and_conjugate_inverts(seed):
    rng = np.random.default_rng(seed)
    a, b, v = random_quats(rng, 8), random_quats(rng, 8), rng.normal(size=(8, 3))
    ra, rb = rot.matrix_from_quat(a), rot.matrix_from_quat(b)
    np.testing.assert_allclose(rot.matrix_from_quat(rot.quat_multiply(a, b)), ra @ rb, atol=1e-12)
    np.testing.assert_allclose(rot.rotate(a, v), np.einsum("nij,nj->ni", ra, v), atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", ra, ra), np.broadcast_to(np.eye(3), (8, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(ra), 1.0, atol=1e-12)
    identity = rot.quat_multiply(a, rot.quat_conjugate(a))
    np.testing.assert_allclose(identity, np.broadcast_to([1.0, 0, 0, 0], (8, 4)), atol=1e-12)
    np.testing.assert_allclose(rot.absolute(rot.relative(a, b), b), a, atol=1e-12)
    np.testing.assert_allclose(rot.relative(b, b), np.broadcast_to([1.0, 0, 0, 0], (8, 4)), atol=1e-12)
    # R(q) v = q ⊗ (0, v) ⊗ q*, the definition, and R(−q) = R(q)
    pure = np.concatenate([np.zeros((8, 1)), v], axis=-1)
    np.testing.assert_allclose(
        rot.quat_multiply(rot.quat_multiply(a, pure), rot.quat_conjugate(a))[:, 1:], rot.rotate(a, v), atol=1e-12
    )
    np.testing.assert_allclose(rot.matrix_from_quat(-a), ra, atol=1e-15)


def test_hand_computed_rotations():
    qz90 = axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(qz90, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-15)
    np.testing.assert_allclose(rot.rotate(qz90, [1.0, 0, 0]), [0, 1.0, 0], atol=1e-15)
    np.testing.assert_allclose(rot.matrix_from_quat(qz90), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    qx90 = axis_angle([1, 0, 0], np.pi / 2)
    # first about x, then about z (R(a ⊗ b) = R(a) R(b)): y ↦ z ↦ z
    np.testing.assert_allclose(rot.rotate(rot.quat_multiply(qz90, qx90), [0, 1.0, 0]), [0, 0, 1.0], atol=1e-15)
    np.testing.assert_allclose(rot.rotate(rot.quat_multiply(qz90, qx90), [1.0, 0, 0]), [0, 1.0, 0], atol=1e-15)


def test_orders_round_trip_and_unknown_order_is_refused():
    q_xyzw = np.array([[0.1, 0.2, 0.3, 0.9], [0.0, 0.0, 0.0, 1.0]])
    wxyz = rot.to_wxyz(q_xyzw, "xyzw")
    np.testing.assert_array_equal(wxyz, [[0.9, 0.1, 0.2, 0.3], [1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(rot.from_wxyz(wxyz, "xyzw"), q_xyzw)
    np.testing.assert_array_equal(rot.to_wxyz(q_xyzw, "wxyz"), q_xyzw)
    np.testing.assert_array_equal(rot.from_wxyz(q_xyzw, "wxyz"), q_xyzw)
    with pytest.raises(ValueError, match="xyzw"):
        rot.to_wxyz(q_xyzw, "zyxw")  # pyright: ignore[reportArgumentType]
    with pytest.raises(ValueError, match="wxyz"):
        rot.from_wxyz(q_xyzw, "WXYZ")  # pyright: ignore[reportArgumentType]


def test_normalize():
    q = np.array([[2.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_allclose(rot.quat_normalize(q), [[1.0, 0, 0, 0], [0.5, 0.5, 0.5, 0.5]])


# --- Gibbs chart -------------------------------------------------------------------------------


@SETTINGS
@given(seed=seeds)
def test_gibbs_round_trip_up_to_pi(seed):
    rng = np.random.default_rng(seed)
    q, angles = random_rotations(rng, 64)
    g = rot.gibbs_from_quat(q)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), np.tan(angles / 2), rtol=1e-9)
    np.testing.assert_allclose(rot.quat_from_gibbs(g), q, atol=1e-12)  # q has w ≥ 0 here
    # g is the same for −q, and q ↦ g ↦ q lands on w ≥ 0
    signs = rng.choice([-1.0, 1.0], size=(64, 1))
    np.testing.assert_array_equal(rot.gibbs_from_quat(signs * q), g)
    np.testing.assert_allclose(rot.quat_from_gibbs(rot.gibbs_from_quat(signs * q)), q, atol=1e-12)
    # g ↦ q ↦ g for any g, large ones included
    g2 = rng.normal(size=(64, 3)) * 10.0 ** rng.uniform(-8, 8, (64, 1))
    np.testing.assert_allclose(rot.gibbs_from_quat(rot.quat_from_gibbs(g2)), g2, rtol=1e-12)
    np.testing.assert_allclose(
        rot.rotation_angle(rot.quat_from_gibbs(g2)), 2 * np.arctan(np.linalg.norm(g2, axis=-1)), rtol=1e-12
    )


def test_gibbs_near_and_at_pi_stays_finite():
    axis = np.array([0.0, 0.6, 0.8])
    at_pi = np.concatenate([[0.0], axis])
    for q in (at_pi, -at_pi, axis_angle(axis, np.pi - 1e-15), np.concatenate([[-1e-300], axis])):
        g = rot.gibbs_from_quat(q)
        assert np.all(np.isfinite(g))
        assert np.linalg.norm(g) <= 1.0 / rot.GIBBS_W_MIN + 1e-3
        np.testing.assert_allclose(np.abs(g / np.linalg.norm(g)), axis, atol=1e-12)
        back = rot.quat_from_gibbs(g)
        assert np.all(np.isfinite(back))
        assert rot.geodesic_angle(back, q) < 1e-11
    np.testing.assert_allclose(rot.gibbs_from_quat(at_pi), axis / rot.GIBBS_W_MIN)
    # float32: ‖g‖² ≈ 10²⁴ would not overflow, but quat_from_gibbs does not even form it
    g32 = rot.gibbs_from_quat(at_pi.astype(np.float32))
    assert g32.dtype == np.float32 and np.all(np.isfinite(g32))
    huge = np.array([1e30, -2e30, 0.0], np.float32)
    q32 = rot.quat_from_gibbs(huge)
    assert q32.dtype == np.float32 and np.all(np.isfinite(q32))
    np.testing.assert_allclose(q32, [0.0, 1 / np.sqrt(5), -2 / np.sqrt(5), 0.0], atol=1e-7)


def test_gibbs_of_hand_computed_rotations():
    np.testing.assert_allclose(rot.gibbs_from_quat(axis_angle([0, 0, 1], np.pi / 2)), [0, 0, 1.0], atol=1e-15)
    np.testing.assert_allclose(
        rot.gibbs_from_quat(axis_angle([1, 0, 0], -2 * np.pi / 3)), [-np.sqrt(3), 0, 0], rtol=1e-14
    )
    np.testing.assert_array_equal(rot.gibbs_from_quat([1.0, 0, 0, 0]), [0.0, 0, 0])
    np.testing.assert_array_equal(rot.quat_from_gibbs([0.0, 0, 0]), [1.0, 0, 0, 0])


# --- angles and averages -----------------------------------------------------------------------


@SETTINGS
@given(seed=seeds)
def test_geodesic_angle_properties(seed):
    rng = np.random.default_rng(seed)
    a, b = random_quats(rng, 32), random_quats(rng, 32)
    theta = rot.geodesic_angle(a, b)
    assert theta.shape == (32,) and np.all(theta >= 0) and np.all(theta <= np.pi)
    np.testing.assert_allclose(rot.geodesic_angle(b, a), theta, atol=1e-14)
    np.testing.assert_allclose(rot.geodesic_angle(-a, b), theta, atol=1e-14)
    np.testing.assert_allclose(rot.geodesic_angle(a, -b), theta, atol=1e-14)
    np.testing.assert_allclose(rot.geodesic_angle(3.0 * a, 0.5 * b), theta, atol=1e-14)
    np.testing.assert_allclose(rot.rotation_angle(rot.relative(b, a)), theta, atol=1e-14)
    np.testing.assert_allclose(theta, 2 * np.arccos(np.minimum(np.abs(np.sum(a * b, -1)), 1.0)), atol=1e-7)
    # the angle between the rotation matrices, from their trace
    ra, rb = rot.matrix_from_quat(a), rot.matrix_from_quat(b)
    cos = (np.einsum("nji,nji->n", ra, rb) - 1) / 2
    np.testing.assert_allclose(np.cos(theta), cos, atol=1e-12)
    # left and right invariance: d(c a, c b) = d(a c, b c) = d(a, b)
    c = random_quats(rng, 32)
    np.testing.assert_allclose(rot.geodesic_angle(rot.quat_multiply(c, a), rot.quat_multiply(c, b)), theta, atol=1e-12)
    np.testing.assert_allclose(rot.geodesic_angle(rot.quat_multiply(a, c), rot.quat_multiply(b, c)), theta, atol=1e-12)


def test_geodesic_angle_hand_computed_and_accurate_near_zero():
    identity = np.array([1.0, 0, 0, 0])
    assert rot.geodesic_angle(identity, axis_angle([0, 0, 1], np.pi / 2)) == pytest.approx(np.pi / 2, abs=1e-15)
    assert rot.geodesic_angle(identity, [0.0, 1, 0, 0]) == pytest.approx(np.pi, abs=1e-15)
    assert rot.geodesic_angle(identity, -identity) == 0.0
    qx = axis_angle([1, 0, 0], np.radians(30))
    qy = axis_angle([0, 1, 0], np.radians(40))
    assert np.degrees(rot.geodesic_angle(qx, axis_angle([1, 0, 0], np.radians(-50)))) == pytest.approx(80, abs=1e-12)
    # 30° about x then 40° about y: cos(θ/2) = cos 15° cos 20°
    expected = 2 * np.arccos(np.cos(np.radians(15)) * np.cos(np.radians(20)))
    assert rot.geodesic_angle(identity, rot.quat_multiply(qy, qx)) == pytest.approx(expected, abs=1e-14)
    for tiny in (1e-8, 1e-12, 1e-15):
        q = axis_angle([0.3, -0.2, 0.9], tiny)
        assert rot.geodesic_angle(identity, q) == pytest.approx(tiny, rel=1e-12)
        assert rot.geodesic_angle(q, -q) < 1e-20  # vec(q* ⊗ q) is rounding, ~1e-26


@SETTINGS
@given(seed=seeds)
def test_markley_mean_about_a_common_axis(seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    centre, n = rng.uniform(-np.pi, np.pi), int(rng.integers(2, 12))
    angles = centre + rng.uniform(-1.0, 1.0, n)
    weights = rng.uniform(0.1, 2.0, n)
    base = random_quats(rng, 1)[0]  # the members are rotations about the axis, then by a common base
    qs = rot.quat_multiply(axis_angle(np.broadcast_to(axis, (n, 3)), angles), base)
    qs = qs * rng.choice([-1.0, 1.0], size=(n, 1))  # sign-flipped members
    # Σ w ⟨q, q_i⟩² = Σ w cos²((φ − θ_i)/2) is largest at φ = atan2(Σ w sin θ_i, Σ w cos θ_i)
    for w in (None, weights):
        ww = np.ones(n) if w is None else w
        phi = np.arctan2(np.sum(ww * np.sin(angles)), np.sum(ww * np.cos(angles)))
        expected = rot.quat_multiply(axis_angle(axis, phi), base)
        mean = rot.markley_mean(qs, w)
        assert mean[0] >= 0 and np.linalg.norm(mean) == pytest.approx(1.0)
        assert rot.geodesic_angle(mean, expected) < 1e-6
    # sign-invariant and batched
    batch = rot.markley_mean(np.stack([qs, -qs, qs[::-1]]))
    np.testing.assert_allclose(batch, np.broadcast_to(rot.markley_mean(qs), (3, 4)), atol=1e-10)


def test_markley_mean_of_a_symmetric_set_is_its_centre():
    centre = axis_angle([1, 2, 3], 0.7)
    spread = axis_angle(np.eye(3), np.full(3, 0.2))
    qs = np.concatenate([rot.quat_multiply(centre, spread), rot.quat_multiply(centre, rot.quat_conjugate(spread))])
    qs[1] *= -1
    assert rot.geodesic_angle(rot.markley_mean(qs), centre) < 1e-7


# --- signs -------------------------------------------------------------------------------------


@SETTINGS
@given(seed=seeds)
def test_continuity_fixes_planted_sign_flips(seed):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 200)[:, None]
    smooth = rot.quat_normalize(np.concatenate([np.cos(3 * t), np.sin(2 * t), t, 0.5 * np.cos(t)], axis=-1))
    assert np.all(np.sum(smooth[1:] * smooth[:-1], -1) > 0)
    recorded = smooth.copy()
    for start in rng.integers(1, 200, int(rng.integers(1, 4))):
        recorded[start:] *= -1  # the recording jumps to −q and stays there
    fixed = rot.continuous(recorded)
    np.testing.assert_array_equal(fixed, smooth * np.sign(recorded[0, 0] * smooth[0, 0]))
    assert np.all(np.sum(fixed[1:] * fixed[:-1], -1) >= 0)
    # batched over demos; then the whole demo onto the goal's hemisphere
    both = rot.continuous(np.stack([recorded, -smooth]))
    np.testing.assert_array_equal(np.abs(both), np.abs(np.stack([smooth, smooth])))
    goal = smooth[-1]
    placed = rot.onto_hemisphere(both, goal)
    np.testing.assert_array_equal(placed[:, -1], np.stack([goal, goal]))
    np.testing.assert_array_equal(rot.continuous(smooth[:1]), smooth[:1])


def test_onto_hemisphere():
    ref = np.array([1.0, 0, 0, 0])
    q = np.array([[-0.6, 0.8, 0, 0], [0.6, 0.8, 0, 0], [0.0, 1.0, 0, 0]])
    np.testing.assert_array_equal(rot.onto_hemisphere(q, ref), [[0.6, -0.8, 0, 0], [0.6, 0.8, 0, 0], [0.0, 1.0, 0, 0]])


# --- angular velocity ----------------------------------------------------------------------------


def _trajectory(t, seed):
    """A smooth orientation q(t) = exp(r(t)) ⊗ q0 with a curved rotation vector r(t), from axis_angle only."""
    rng = np.random.default_rng(seed)
    c = 0.5 * rng.normal(size=(3, 3))
    q0 = random_quats(rng, 1)[0]
    tt = np.asarray(t)[..., None]
    r = c[0] * np.sin(tt) + c[1] * tt**2 + c[2] * np.cos(2 * tt)
    qr = axis_angle(r, np.linalg.norm(r, axis=-1))
    return rot.quat_multiply(qr, q0)


@pytest.mark.parametrize("seed", range(6))
def test_omega_from_gibbs_rate_matches_finite_differences(seed):
    rng = np.random.default_rng(seed + 100)
    h = 1e-6
    t = np.linspace(-1.0, 1.0, 15)
    goal = rot.quat_multiply(_trajectory(0.0, seed), axis_angle(rng.normal(size=3), 1.0))
    q, q_plus, q_minus = _trajectory(t, seed), _trajectory(t + h, seed), _trajectory(t - h, seed)
    qdot = (q_plus - q_minus) / (2 * h)
    # ω from the definitions: world q̇ = ½ ω ⊗ q, body q̇ = ½ q ⊗ ω_b
    omega_world = 2 * rot.quat_multiply(qdot, rot.quat_conjugate(q))[:, 1:]
    omega_body = 2 * rot.quat_multiply(rot.quat_conjugate(q), qdot)[:, 1:]
    np.testing.assert_allclose(omega_body, rot.rotate(rot.quat_conjugate(q), omega_world), atol=1e-8)
    g_of = lambda qq: rot.gibbs_from_quat(rot.relative(qq, goal))
    g = g_of(q)
    gdot = (g_of(q_plus) - g_of(q_minus)) / (2 * h)
    scale = 1.0 + np.linalg.norm(gdot, axis=-1, keepdims=True)
    assert np.all(np.linalg.norm(g, axis=-1) < 50)  # the chart is well conditioned along this path

    # sdsef's convention: world frame, ω' = R(goal)ᵀ ω
    omega_goal = rot.omega_in_goal_frame(omega_world, goal)
    np.testing.assert_allclose(rot.omega_in_world_frame(omega_goal, goal), omega_world, atol=1e-12)
    np.testing.assert_allclose(
        rot.omega_in_world_frame(rot.omega_from_gibbs_rate(g, gdot), goal), omega_world, atol=1e-6
    )
    np.testing.assert_allclose(rot.gibbs_rate_from_omega(g, omega_goal) / scale, gdot / scale, atol=1e-6)
    # the body frame: the goal does not enter
    np.testing.assert_allclose(rot.omega_from_gibbs_rate(g, gdot, "body"), omega_body, atol=1e-6)
    np.testing.assert_allclose(rot.gibbs_rate_from_omega(g, omega_body, "body") / scale, gdot / scale, atol=1e-6)

    # the issue's formula, written out: ġ = ½ (I + [g]× + g gᵀ) ω holds for the body ω ...
    issue = np.stack([0.5 * (np.eye(3) + skew(gi) + np.outer(gi, gi)) @ wi for gi, wi in zip(g, omega_body)])
    np.testing.assert_allclose(issue / scale, gdot / scale, atol=1e-6)
    # ... and not for the world ω in goal axes, for which ½ (I − [g]× + g gᵀ) does
    wrong = np.stack([0.5 * (np.eye(3) + skew(gi) + np.outer(gi, gi)) @ wi for gi, wi in zip(g, omega_goal)])
    assert np.max(np.abs(wrong - gdot) / scale) > 1e-2
    world = np.stack([0.5 * (np.eye(3) - skew(gi) + np.outer(gi, gi)) @ wi for gi, wi in zip(g, omega_goal)])
    np.testing.assert_allclose(world / scale, gdot / scale, atol=1e-6)


@SETTINGS
@given(seed=seeds)
def test_rate_maps_are_inverse(seed):
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(16, 3)) * 10.0 ** rng.uniform(-3, 3, (16, 1))
    omega = rng.normal(size=(16, 3))
    for frame in ("world", "body"):
        gdot = rot.gibbs_rate_from_omega(g, omega, frame)
        np.testing.assert_allclose(rot.omega_from_gibbs_rate(g, gdot, frame), omega, rtol=1e-8, atol=1e-9)
    with pytest.raises(ValueError, match="frame"):
        rot.gibbs_rate_from_omega(g, omega, "spatial")  # pyright: ignore[reportArgumentType]
    with pytest.raises(ValueError, match="frame"):
        rot.omega_from_gibbs_rate(g, omega, "spatial")  # pyright: ignore[reportArgumentType]


@SETTINGS
@given(seed=seeds)
def test_exp_step_integrates_constant_omega_exactly(seed):
    rng = np.random.default_rng(seed)
    q0 = random_quats(rng, 8)
    omega = rng.normal(size=(8, 3)) * 10.0 ** rng.uniform(-10, 1, (8, 1))
    dt, steps = 0.01, 250
    q = q0
    for _ in range(steps):
        q = rot.exp_step(q, omega, dt)
    speed = np.linalg.norm(omega, axis=-1)
    expected = rot.quat_multiply(axis_angle(omega, speed * dt * steps), q0)  # rotation by ‖ω‖t about ω̂, in the world
    assert np.max(rot.geodesic_angle(q, expected)) < 1e-11
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-14)
    # one step of a per-sample dt; ω = 0 leaves q as it is
    dts = rng.uniform(0, 0.1, 8)
    expected = rot.quat_multiply(axis_angle(omega, speed * dts), q0)
    assert np.max(rot.geodesic_angle(rot.exp_step(q0, omega, dts), expected)) < 1e-13
    np.testing.assert_allclose(rot.exp_step(q0, np.zeros(3), dt), q0, atol=1e-15)


def test_exp_step_is_the_world_frame_rate():
    rng = np.random.default_rng(3)
    q, omega, h = random_quats(rng, 4), rng.normal(size=(4, 3)), 1e-6
    qdot = (rot.exp_step(q, omega, h) - rot.exp_step(q, omega, -h)) / (2 * h)
    np.testing.assert_allclose(
        qdot, 0.5 * rot.quat_multiply(np.concatenate([np.zeros((4, 1)), omega], -1), q), atol=1e-8
    )


def test_float32_stays_float32():
    rng = np.random.default_rng(0)
    q = random_quats(rng, 5).astype(np.float32)
    w = rng.normal(size=(5, 3)).astype(np.float32)
    outputs = [
        rot.quat_multiply(q, q),
        rot.continuous(q),
        rot.markley_mean(q),
        rot.geodesic_angle(q, q[::-1]),
        rot.gibbs_from_quat(q),
        rot.quat_from_gibbs(w),
        rot.omega_from_gibbs_rate(w, w),
        rot.gibbs_rate_from_omega(w, w),
        rot.rotate(q, w),
        rot.matrix_from_quat(q),
        rot.exp_step(q, w, 0.01),
        rot.to_wxyz(q, "xyzw"),
    ]
    assert all(o.dtype == np.float32 for o in outputs)


# --- numpy and JAX -----------------------------------------------------------------------------


def _all_functions(q, b, v, g, qs):
    return {
        "multiply": rot.quat_multiply(q, b),
        "conjugate": rot.quat_conjugate(q),
        "normalize": rot.quat_normalize(2.0 * q),
        "to_wxyz": rot.to_wxyz(q, "xyzw"),
        "from_wxyz": rot.from_wxyz(q, "xyzw"),
        "continuous": rot.continuous(qs),
        "hemisphere": rot.onto_hemisphere(q, b),
        "markley": rot.markley_mean(qs),
        "markley_weighted": rot.markley_mean(qs, qs[..., 0] ** 2),
        "geodesic": rot.geodesic_angle(q, b),
        "angle": rot.rotation_angle(q),
        "gibbs": rot.gibbs_from_quat(q),
        "from_gibbs": rot.quat_from_gibbs(g),
        "relative": rot.relative(q, b),
        "absolute": rot.absolute(q, b),
        "omega": rot.omega_from_gibbs_rate(g, v),
        "omega_body": rot.omega_from_gibbs_rate(g, v, "body"),
        "gdot": rot.gibbs_rate_from_omega(g, v),
        "to_goal": rot.omega_in_goal_frame(v, b),
        "to_world": rot.omega_in_world_frame(v, b),
        "rotate": rot.rotate(q, v),
        "matrix": rot.matrix_from_quat(q),
        "exp_step": rot.exp_step(q, v, 0.05),
        "exp_step_zero": rot.exp_step(q, 0.0 * v, 0.05),
    }


def _inputs():
    rng = np.random.default_rng(7)
    q, b = random_quats(rng, 6), random_quats(rng, 6)
    v, g = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    qs = rot.quat_multiply(axis_angle(rng.normal(size=(9, 3)), rng.uniform(0, 0.5, 9)), q[0])
    qs[3:] *= -1
    return q, b, v, g, qs


@pytest.mark.parametrize("x64", [False, True])
def test_numpy_and_jax_agree(x64):
    inputs = _inputs()
    expected = _all_functions(*inputs)
    with jax.enable_x64(x64):
        dtype = jnp.float64 if x64 else jnp.float32
        got = jax.jit(_all_functions)(*(jnp.asarray(a, dtype) for a in inputs))
        for name, value in got.items():
            assert isinstance(value, jax.Array) and value.dtype == dtype, name
            np.testing.assert_allclose(np.asarray(value), expected[name], atol=1e-12 if x64 else 2e-5, err_msg=name)
    # an explicit namespace, and a numpy argument beside a JAX one
    np.testing.assert_allclose(rot.quat_multiply(inputs[0], inputs[1], xp=jnp), expected["multiply"], atol=2e-5)
    mixed = rot.relative(jnp.asarray(inputs[0], jnp.float32), inputs[1])
    assert isinstance(mixed, jax.Array)


def test_jax_gradients_are_finite_at_the_singular_points():
    weights = jnp.asarray([0.1, 0.2, 0.3, 0.4])

    @jax.jit
    def derivatives(q, w):
        step = lambda w: jnp.sum(rot.exp_step(q, w, 0.1) * weights)
        return (
            jax.grad(lambda a: rot.geodesic_angle(a, q))(q),  # at a = b
            jax.grad(step)(w),  # at ω = 0
            jax.jacfwd(rot.quat_from_gibbs)(w),  # at g = 0
            jax.jacfwd(rot.gibbs_from_quat)(jnp.asarray([0.0, 1.0, 0.0, 0.0], w.dtype)),  # at θ = π
        )

    with jax.enable_x64(True):
        q = jnp.asarray([0.6, 0.0, 0.8, 0.0])
        grad_angle, grad_step, jac_from_gibbs, jac_gibbs = (np.asarray(a) for a in derivatives(q, jnp.zeros(3)))
        assert np.all(np.isfinite(grad_angle)) and np.all(np.isfinite(jac_gibbs))
        # d/dω of exp(½ ω dt) ⊗ q at ω = 0 is ½ dt (0, e_i) ⊗ q
        basis = np.concatenate([np.zeros((3, 1)), np.eye(3)], axis=-1)
        expected = 0.5 * 0.1 * np.asarray(rot.quat_multiply(basis, np.asarray(q))) @ np.asarray(weights)
        np.testing.assert_allclose(grad_step, expected, atol=1e-15)
        np.testing.assert_allclose(jac_from_gibbs, np.eye(4)[:, 1:], atol=1e-15)


def test_relative_is_exactly_the_identity_at_the_goal_for_either_sign():
    # An l2 field moves at unit latent speed at any g != 0: a goal pose must map to g = 0 exactly.
    goals = rot.quat_normalize(np.random.default_rng(11).normal(size=(500, 4)))
    for q in (goals, -goals):
        rel = rot.relative(q, goals)
        assert not np.any(rel[:, 1:]) and not np.any(rot.gibbs_from_quat(rel))
