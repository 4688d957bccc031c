"""Tests of gkb.quality: Ferrari-Canny epsilon, force closure and GWS volume."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull, QhullError

from gkb import quality
from gkb.quality import contact_wrenches, ferrari_canny, force_closure, gws_volume

CUBE_RADIUS = np.sqrt(3.0)  # max distance from the centre of the cube [-1, 1]^3 to its surface
FACE_CENTRES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)


def _require_numba():
    """The compiled search; skips the test without numba (or with GKB_QUALITY_NUMBA=0)."""
    kernel = quality._numba_expand()
    if kernel is None:
        pytest.skip("numba is not installed or is disabled by GKB_QUALITY_NUMBA=0")
    return kernel


@pytest.fixture(params=["numpy", "numba"])
def path(request, monkeypatch):
    """Run a test once with the pure-numpy search and once with the numba one."""
    if request.param == "numpy":
        monkeypatch.setattr(quality, "_ACCEL", {"tried": True, "expand": None})
    else:
        _require_numba()
    return request.param


def qhull_epsilon(W: np.ndarray) -> float:
    """Reference: the smallest facet offset of the full Qhull hull, 0.0 if not positive."""
    try:
        hull = ConvexHull(W)
    except QhullError:
        return 0.0
    eps = float(np.min(-hull.equations[:, -1]))
    scale = np.sqrt((W**2).sum(axis=1).max())
    return eps if eps > 1e-12 * scale else 0.0


def random_grasp(rng: np.random.Generator, n: int):
    """n contacts on the unit sphere, normals roughly inward, random friction."""
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    nrm = -p + 0.4 * rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    mu = rng.uniform(0.1, 1.0, size=n)
    return p, nrm, mu


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def off_centre_cube_contacts():
    """Two frictionless-friendly contacts on every face of the cube [-1, 1]^3, off centre."""
    points, normals = [], []
    for axis in range(3):
        b1, b2 = (axis + 1) % 3, (axis + 2) % 3
        for sign, offsets in ((1, [(0.5, 0.0), (-0.5, 0.5)]), (-1, [(0.0, 0.5), (0.5, -0.5)])):
            for o1, o2 in offsets:
                p = np.zeros(3)
                p[axis], p[b1], p[b2] = sign, o1, o2
                n = np.zeros(3)
                n[axis] = -sign
                points.append(p)
                normals.append(n)
    return np.array(points), np.array(normals)


# ----------------------------------------------------------------------------- wrenches


def test_contact_wrenches_follow_the_definition():
    rng = np.random.default_rng(1)
    p, n, mu = random_grasp(rng, 5)
    center = np.array([0.1, -0.2, 0.3])
    W = contact_wrenches(p, n, mu, center, 2.0, edges=6)
    assert W.shape == (30, 6)
    f, tau = W[:, :3].reshape(5, 6, 3), W[:, 3:].reshape(5, 6, 3)
    # unit normal component, tangential part of length mu, evenly spread, torque = r x f / R
    np.testing.assert_allclose(np.einsum("ikj,ij->ik", f, n), 1.0, atol=1e-12)
    tang = f - n[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tang, axis=2), mu[:, None] * np.ones(6), atol=1e-12)
    cosines = np.einsum("ij,ij->i", tang[:, 0], tang[:, 1]) / mu**2
    np.testing.assert_allclose(cosines, np.cos(2 * np.pi / 6), atol=1e-12)
    np.testing.assert_allclose(tau, np.cross((p - center)[:, None, :], f) / 2.0, atol=1e-12)
    # the first tangent follows the lever arm (rigid-motion invariant cone)
    lever = p - center
    lever_t = lever - np.einsum("ij,ij->i", lever, n)[:, None] * n
    np.testing.assert_allclose(
        tang[:, 0] / mu[:, None], lever_t / np.linalg.norm(lever_t, axis=1)[:, None], atol=1e-12
    )


def test_contact_wrenches_accept_lists_and_scalar_mu():
    W = contact_wrenches([[1, 0, 0]], [[-1, 0, 0]], 0.5, [0, 0, 0], 1.0, edges=4)
    assert W.shape == (4, 6)
    np.testing.assert_allclose(W[:, 0], -1.0)
    assert contact_wrenches([], [], 0.5, [0, 0, 0], 1.0).shape == (0, 6)


# ----------------------------------------------------------------------------- known answers


def test_no_contacts_and_one_contact_are_not_force_closure(path):
    for p, n in (([], []), (FACE_CENTRES[:1], -FACE_CENTRES[:1])):
        assert ferrari_canny(p, n, 0.5, np.zeros(3), CUBE_RADIUS) == 0.0
        assert force_closure(p, n, 0.5, np.zeros(3), CUBE_RADIUS) is False
        assert gws_volume(p, n, 0.5, np.zeros(3), CUBE_RADIUS) == 0.0


def test_two_antipodal_contacts_give_zero(path):
    p, n = FACE_CENTRES[:2], -FACE_CENTRES[:2]
    for mu in (0.0, 0.5, 2.0):
        assert ferrari_canny(p, n, mu, np.zeros(3), CUBE_RADIUS) == 0.0
        assert not force_closure(p, n, mu, np.zeros(3), CUBE_RADIUS)
        assert gws_volume(p, n, mu, np.zeros(3), CUBE_RADIUS) == 0.0


def test_contacts_on_one_face_give_zero(path):
    xy = np.array([[0.5, 0.5], [-0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [0.0, 0.0], [0.9, -0.2]])
    p = np.column_stack([xy, np.ones(len(xy))])  # face z = 1 of the box [-1, 1]^3
    n = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    for mu in (0.3, 1.0, 5.0):
        assert ferrari_canny(p, n, mu, np.zeros(3), CUBE_RADIUS) == 0.0
        assert not force_closure(p, n, mu, np.zeros(3), CUBE_RADIUS)


def test_coplanar_and_duplicate_contacts_give_zero(path):
    # the same contact many times: a flat wrench set
    p = np.tile([[1.0, 0.0, 0.0]], (5, 1))
    assert ferrari_canny(p, -p, 0.5, np.zeros(3), 1.0) == 0.0
    # frictionless contacts in the plane z = 0 pushing within it: the wrenches span only
    # (fx, fy, tau_z), nothing resists a force along z
    ang = np.linspace(0, 2 * np.pi, 9)[:-1]
    p = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(8)])
    n = -np.column_stack([np.cos(ang + 0.3), np.sin(ang + 0.3), np.zeros(8)])
    assert ferrari_canny(p, n, 0.0, np.zeros(3), 1.0) == 0.0
    assert not force_closure(p, n, 0.0, np.zeros(3), 1.0)
    # duplicated wrenches of a force-closure grasp change nothing
    p, n = off_centre_cube_contacts()
    eps = ferrari_canny(p, n, 0.4, np.zeros(3), CUBE_RADIUS)
    twice = ferrari_canny(np.vstack([p, p]), np.vstack([n, n]), 0.4, np.zeros(3), CUBE_RADIUS)
    assert twice == pytest.approx(eps, rel=1e-12)


def test_cube_face_centres_with_friction_match_qhull(path):
    for mu in (0.2, 0.5, 1.0):
        eps = ferrari_canny(FACE_CENTRES, -FACE_CENTRES, mu, np.zeros(3), CUBE_RADIUS)
        assert force_closure(FACE_CENTRES, -FACE_CENTRES, mu, np.zeros(3), CUBE_RADIUS)
        W = contact_wrenches(FACE_CENTRES, -FACE_CENTRES, mu, np.zeros(3), CUBE_RADIUS)
        hull = ConvexHull(W)
        expected = np.min(-hull.equations[:, -1])
        assert expected > 0
        assert eps == pytest.approx(expected, rel=1e-12)
        # By hand: the cones' edges are along the face axes and diagonals.  For a pure torque
        # about the body diagonal u = (1, 1, 1) / sqrt(3), the best edge of every contact is a
        # diagonal one, giving u . tau = mu (cos 45 + sin 45) / (R sqrt(3)) = mu sqrt(2) / 3,
        # and that is the weakest direction of this grasp.
        u = np.r_[0, 0, 0, 1, 1, 1] / np.sqrt(3)
        assert np.max(W @ u) == pytest.approx(mu * np.sqrt(2) / 3, rel=1e-12)
        assert eps == pytest.approx(mu * np.sqrt(2) / 3, rel=1e-12)


def test_frictionless_point_contacts_on_a_cube(path):
    # six frictionless face-centre contacts cannot resist torque
    assert ferrari_canny(FACE_CENTRES, -FACE_CENTRES, 0.0, np.zeros(3), CUBE_RADIUS) == 0.0
    assert not force_closure(FACE_CENTRES, -FACE_CENTRES, 0.0, np.zeros(3), CUBE_RADIUS)
    # twelve off-centre frictionless contacts are force closure
    p, n = off_centre_cube_contacts()
    eps = ferrari_canny(p, n, 0.0, np.zeros(3), CUBE_RADIUS)
    assert force_closure(p, n, 0.0, np.zeros(3), CUBE_RADIUS)
    W = np.column_stack([n, np.cross(p, n) / CUBE_RADIUS])  # one wrench per contact
    assert eps == pytest.approx(qhull_epsilon(W), rel=1e-12)
    assert gws_volume(p, n, 0.0, np.zeros(3), CUBE_RADIUS) == pytest.approx(
        ConvexHull(W).volume, rel=1e-9
    )


def test_epsilon_increases_with_friction(path):
    p, n = off_centre_cube_contacts()
    values = [ferrari_canny(p, n, mu, np.zeros(3), CUBE_RADIUS) for mu in np.linspace(0, 1, 6)]
    assert np.all(np.diff(values) > 0)
    values = [
        ferrari_canny(FACE_CENTRES, -FACE_CENTRES, mu, np.zeros(3), CUBE_RADIUS)
        for mu in (0.0, 0.1, 0.3, 0.6, 1.0)
    ]
    assert values[0] == 0.0 and np.all(np.diff(values) > 0)


# ----------------------------------------------------------------------------- against qhull


def test_random_grasps_agree_with_qhull(path):
    rng = np.random.default_rng(12345)
    positive = 0
    for n in (3, 4, 5, 6, 8, 10, 12):
        for _ in range(4):
            p, nrm, mu = random_grasp(rng, n)
            center = rng.normal(scale=0.1, size=3)
            W = contact_wrenches(p, nrm, mu, center, 1.2)
            expected = qhull_epsilon(W)
            eps = ferrari_canny(p, nrm, mu, center, 1.2)
            if expected == 0.0:
                assert eps == 0.0
            else:
                positive += 1
                assert eps == pytest.approx(expected, rel=1e-9)
            assert force_closure(p, nrm, mu, center, 1.2) == (eps > 0)
    assert positive >= 15  # the sample exercises the positive case


def test_sphere_and_box_surface_grasps_agree_with_qhull(path):
    rng = np.random.default_rng(99)
    half = np.array([1.0, 0.6, 0.4])
    for n in (4, 6, 9):
        for _ in range(3):
            # on a sphere the normals pass through the centre: torque from friction only
            p = rng.normal(size=(n, 3))
            p /= np.linalg.norm(p, axis=1)[:, None]
            mu = rng.uniform(0.2, 1.0)
            W = contact_wrenches(p, -p, mu, np.zeros(3), 1.0)
            assert ferrari_canny(p, -p, mu, np.zeros(3), 1.0) == pytest.approx(
                qhull_epsilon(W), rel=1e-9, abs=1e-15
            )
            # on the faces of a box, with the exact face normals
            axis = rng.integers(0, 3, size=n)
            sign = rng.choice([-1.0, 1.0], size=n)
            p = rng.uniform(-1, 1, size=(n, 3)) * half
            p[np.arange(n), axis] = sign * half[axis]
            nrm = np.zeros((n, 3))
            nrm[np.arange(n), axis] = -sign
            W = contact_wrenches(p, nrm, mu, np.zeros(3), np.linalg.norm(half))
            assert ferrari_canny(p, nrm, mu, np.zeros(3), np.linalg.norm(half)) == (
                pytest.approx(qhull_epsilon(W), rel=1e-9, abs=1e-15)
            )


def test_numpy_and_numba_paths_give_identical_results():
    _require_numba()
    rng = np.random.default_rng(7)
    for n in (4, 6, 10, 16):
        for _ in range(5):
            W = contact_wrenches(*random_grasp(rng, n), np.zeros(3), 1.0)
            saved = dict(quality._ACCEL)
            try:
                quality._ACCEL.update(tried=True, expand=None)
                by_numpy = quality._epsilon(W)
            finally:
                quality._ACCEL.update(saved)
            assert quality._epsilon(W) == by_numpy


def test_a_step_that_adds_no_facet_gives_both_paths_the_same_value(path):
    """Six contacts of a closed hand on a box, four of them on one face: a step of the search
    sees facets without a ridge seen once, so it adds none (the numpy path had raised)."""
    points = np.array([[-0.0254, -0.0254, -0.059630197022949256], [-0.0254, -0.002409068234976805, -0.0084317389107503],
                       [-0.0254, -0.0254, 0.05963019702294922], [-0.0254, -0.004219217817285738, 0.006621589328441355],
                       [-0.0254, 0.0254, 0.012499999999999997], [-0.0254, 0.0254, 0.0]])
    normals = np.array([[0.11199070552447796, 0.9937092541966838, -3.592307677170678e-13],
                        [1.0, -2.561072147372807e-13, 2.0488577178982454e-12],
                        [0.11199070552422065, 0.9937092541967129, 3.592307677168186e-13],
                        [1.0, 2.048857717906641e-12, -2.048857717906641e-12],
                        [0.19484889292621818, -0.980833272745897, 1.1362792799247091e-12],
                        [0.9974414982549713, -0.07148746434780105, 1.1841220223889373e-13]])
    eps = ferrari_canny(points, normals, np.full(6, 0.6), np.zeros(3), 0.09588289732793852)
    W = contact_wrenches(points, normals, np.full(6, 0.6), np.zeros(3), 0.09588289732793852)
    assert eps == pytest.approx(qhull_epsilon(W), rel=1e-9) and eps > 0.05


def test_hull_fallback_agrees(monkeypatch):
    rng = np.random.default_rng(3)
    W = contact_wrenches(*random_grasp(rng, 6), np.zeros(3), 1.0)
    direct = quality._epsilon(W)[0]
    monkeypatch.setattr(quality, "_MAX_KEYED", 0)  # too many wrenches: full hull
    assert quality._epsilon(W)[0] == pytest.approx(direct, rel=1e-12)


# ----------------------------------------------------------------------------- invariances


def _force_closure_grasp(rng, n=6):
    while True:
        p, nrm, mu = random_grasp(rng, n)
        if ferrari_canny(p, nrm, mu, np.zeros(3), 1.0) > 0.01:
            return p, nrm, mu


def test_invariant_under_rigid_motion(path):
    rng = np.random.default_rng(11)
    for _ in range(3):
        p, n, mu = _force_closure_grasp(rng)
        center = rng.normal(scale=0.1, size=3)
        rot, shift = random_rotation(rng), rng.normal(size=3)
        eps = ferrari_canny(p, n, mu, center, 1.3)
        moved = ferrari_canny(p @ rot.T + shift, n @ rot.T, mu, rot @ center + shift, 1.3)
        assert eps > 0
        assert moved == pytest.approx(eps, rel=1e-10)
        vol = gws_volume(p, n, mu, center, 1.3)
        assert gws_volume(p @ rot.T + shift, n @ rot.T, mu, rot @ center + shift, 1.3) == (
            pytest.approx(vol, rel=1e-9)
        )


def test_invariant_under_scaling(path):
    rng = np.random.default_rng(12)
    p, n, mu = _force_closure_grasp(rng)
    center = np.array([0.05, 0.0, -0.02])
    eps = ferrari_canny(p, n, mu, center, 1.1)
    for s in (1e-3, 0.37, 250.0):
        assert ferrari_canny(p * s, n, mu, center * s, 1.1 * s) == pytest.approx(eps, rel=1e-10)
        assert force_closure(p * s, n, mu, center * s, 1.1 * s)


def test_results_are_deterministic_and_lists_work(path):
    p, n, mu = _force_closure_grasp(np.random.default_rng(5))
    first = ferrari_canny(p.tolist(), n.tolist(), mu.tolist(), [0, 0, 0], 1.0)
    assert all(ferrari_canny(p, n, mu, np.zeros(3), 1.0) == first for _ in range(3))
    # unnormalised normals are normalised
    assert ferrari_canny(p, 3 * n, mu, np.zeros(3), 1.0) == pytest.approx(first, rel=1e-12)


def test_gws_volume_matches_qhull_and_is_zero_when_flat():
    rng = np.random.default_rng(4)
    p, n, mu = random_grasp(rng, 5)
    W = contact_wrenches(p, n, mu, np.zeros(3), 1.0)
    assert gws_volume(p, n, mu, np.zeros(3), 1.0) == pytest.approx(ConvexHull(W).volume, rel=1e-12)
    assert gws_volume(FACE_CENTRES[:2], -FACE_CENTRES[:2], 0.5, np.zeros(3), 1.0) == 0.0
    assert gws_volume(FACE_CENTRES, -FACE_CENTRES, 0.0, np.zeros(3), 1.0) == 0.0


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"points": np.zeros((3, 2))}, "points must have shape"),
        ({"points": [[0, 0, 1], [1, 0]]}, "points must be an array"),
        ({"normals": np.ones((2, 3))}, "normals must have shape"),
        ({"normals": np.zeros((3, 3))}, "non-zero"),
        ({"mu": [0.5, 0.5]}, "mu must be a scalar or have shape"),
        ({"mu": -0.1}, "mu must be >= 0"),
        ({"center": [0, 0]}, "center must have shape"),
        ({"points": [[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]}, "finite"),
        ({"mu": np.inf}, "finite"),
        ({"max_radius": 0.0}, "max_radius must be a positive scalar"),
        ({"max_radius": [1.0, 2.0]}, "max_radius must be a positive scalar"),
        ({"edges": 2}, "edges must be an integer >= 3"),
        ({"edges": 4.5}, "edges must be an integer >= 3"),
        ({"points": np.eye(3) * 1e307, "max_radius": 1e-300}, "overflow"),
    ],
)
def test_bad_input_raises_value_error(kwargs, match):
    args = {
        "points": np.eye(3),
        "normals": -np.eye(3),
        "mu": 0.5,
        "center": np.zeros(3),
        "max_radius": 1.0,
        "edges": 8,
    }
    args.update(kwargs)
    for func in (contact_wrenches, ferrari_canny, force_closure, gws_volume):
        with pytest.raises(ValueError, match=match):
            func(**args)


def test_wrench_space_gap_is_zero_in_force_closure_and_grows_away_from_it():
    from gkb.quality import wrench_space_gap

    p = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    assert wrench_space_gap(p, -p, 0.5, np.zeros(3), 1.0) == pytest.approx(0.0, abs=1e-9)
    # three pushes from one side: the force part of every wrench has x = -1, so the hull is
    # at least 1 away from the origin, and exactly 1 (the frictionless normal at the centre)
    one_side = np.array([[1.0, 0, 0], [1.0, 0.1, 0], [1.0, 0, 0.1]])
    n = np.tile([-1.0, 0, 0], (3, 1))
    assert wrench_space_gap(one_side, n, 0.5, np.zeros(3), 1.0) == pytest.approx(1.0, abs=1e-4)
    # a contact on the far side closes the gap; a rigid motion changes nothing
    two = np.vstack([one_side, [[-1.0, 0, 0]]])
    assert wrench_space_gap(two, np.vstack([n, [[1.0, 0, 0]]]), 0.5, np.zeros(3), 1.0) < 0.5
    R = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    t = np.array([0.3, -0.2, 0.1])
    assert wrench_space_gap(one_side @ R.T + t, n @ R.T, 0.5, t, 1.0) == pytest.approx(
        wrench_space_gap(one_side, n, 0.5, np.zeros(3), 1.0), abs=1e-6)
    assert wrench_space_gap(np.zeros((0, 3)), np.zeros((0, 3)), 0.5, np.zeros(3), 1.0) == float("inf")


def test_ctrl_c_while_numba_compiles_is_an_interrupt_not_numbas_failure(monkeypatch):
    """numba reports an interrupt inside compiled code as a SystemError whose cause is the
    KeyboardInterrupt; during the first compile that must end the run, not switch epsilon
    to numpy with a warning."""
    import warnings

    import numba

    from gkb import quality

    def interrupted(*a, **kw):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("<function> returned a result with an exception set") from exc

    monkeypatch.setitem(quality._ACCEL, "tried", False)
    monkeypatch.setitem(quality._ACCEL, "expand", None)
    monkeypatch.setattr(numba, "njit", interrupted)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(KeyboardInterrupt):
            quality._numba_expand()
    assert quality._ACCEL["tried"] is False  # the next call compiles again


def test_ctrl_c_that_the_compiler_swallowed_still_ends_the_run(monkeypatch):
    """llvmlite calls back into Python while numba compiles; a KeyboardInterrupt raised in such
    a callback is printed as ignored and lost, and the compile ends normally. gkb's handler
    has noted the signal: the first epsilon call raises it, so Ctrl-C (or SIGTERM) during the
    compile ends the run instead of letting it finish."""
    import numba

    from gkb import errors, quality

    def swallowing(fn=None, **kw):
        def compile(f):
            def kernel(*a):
                errors.SIGINT_SEEN[0] = True  # the handler ran; its exception went nowhere
                return f(*a)
            return kernel
        return compile(fn) if fn is not None else compile

    monkeypatch.setitem(quality._ACCEL, "tried", False)
    monkeypatch.setitem(quality._ACCEL, "expand", None)
    monkeypatch.setattr(numba, "njit", swallowing)
    monkeypatch.setattr(errors, "SIGINT_SEEN", [False])
    with pytest.raises(KeyboardInterrupt):
        quality._numba_expand()
    assert quality._ACCEL["tried"] is False
