"""The block-wise normal equations equal J^T J, J^T r of the sparse Jacobian.

``normal_equations`` forms ``H_pp``, ``H_pf``, ``H_ff`` and the gradient
directly from the factors' Jacobian blocks and ``reduce`` the Schur
complement chunk by chunk of points; the reference here is the whitened
sparse Jacobian of :func:`ads40tri.solve.layout.sparse_jacobian` and dense algebra.
"""

import importlib

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import ads40tri
from ads40tri.solve.elimination import damped_step, factor_schur, reduce
from ads40tri.solve.layout import Layout, sparse_jacobian
from ads40tri.solve.normal_equations import ChunkPlan, NormalEquations, block_diagonal, normal_equations, point_blocks
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate
from ads40tri.solve.robust import RobustLoss, reweight
from ads40tri.solve.weights import ObservationWeights

RTOL = 1e-10  # relative to the largest entry of each compared matrix

try:  # the LM module (``adjust`` in older trees; the package's ``adjust`` is a function)
    _lm = importlib.import_module("ads40tri.solve.lm")
except ImportError:  # pragma: no cover
    _lm = importlib.import_module("ads40tri.adjust")

SWITCHES = {
    "all": {},
    "lever fixed": {"estimate_lever_arm": False},
    "no imu": {"use_imu": False},
}


@pytest.fixture(scope="module", params=list(SWITCHES))
def problem(request):
    block, _ = ads40tri.simulate(ads40tri.preset("small", seed=3))
    return build_problem(ads40tri.with_switches(block, **SWITCHES[request.param]))


def _weights_with_exclusions(problem):
    """Some image, GPS, IMU and control factors excluded, and all rays of one point (anchored)."""
    rng = np.random.default_rng(7)
    obs = problem.block.observations
    image = rng.random(len(obs)) < 0.1
    image |= obs.point == obs.point[0]
    weights = ObservationWeights.ones(problem).without(
        image=image, gps=rng.random(problem.n_fixes) < 0.2, imu=rng.random(problem.n_fixes) < 0.2,
        control=np.arange(len(problem.block.control)) == 0,
    )
    anchored = _lm.anchored_points(problem, weights)
    assert obs.point[0] in anchored
    # as the solver does: a point left with one ray loses that ray too
    return weights.without(image=np.isin(obs.point, anchored)), anchored


CASES = ("plain", "robust", "excluded")


def _linearization(problem, case):
    state = problem.initial
    if case == "plain":
        return evaluate(problem, state, True), None
    if case == "robust":
        lin = evaluate(problem, state, True, ObservationWeights.ones(problem))
        reweight(lin, RobustLoss("huber", 0.5))
        return lin, None
    weights, anchored = _weights_with_exclusions(problem)
    lin = evaluate(problem, state, True, weights)
    reweight(lin, RobustLoss("cauchy", 2.0))
    return lin, anchored


def _reference(problem, lin, layout, anchored):
    """Dense H = J^T J and g = J^T r split at the points."""
    jac, res = sparse_jacobian(problem, lin, layout, anchored)
    h = (jac.T @ jac).toarray()
    g = jac.T @ res
    fo = layout.fix_offset
    return h[:fo, :fo], h[:fo, fo:], h[fo:, fo:], g[:fo], g[fo:], jac


def _close(actual, expected):
    actual = actual.toarray() if sp.issparse(actual) else np.asarray(actual)
    expected = expected.toarray() if sp.issparse(expected) else np.asarray(expected)
    assert actual.shape == expected.shape
    scale = max(float(np.abs(expected).max()), 1e-300) if expected.size else 1.0
    err = float(np.abs(actual - expected).max()) if expected.size else 0.0
    assert err <= RTOL * scale, f"relative error {err / scale:.3g}"


def _point_block_diagonal(hpp_dense, n_points):
    blocks = hpp_dense.reshape(n_points, 3, n_points, 3)
    idx = np.arange(n_points)
    diag = blocks[idx, :, idx, :]
    off = blocks.copy()
    off[idx, :, idx, :] = 0.0
    return diag, np.abs(off).max() if off.size else 0.0


@pytest.mark.parametrize("case", CASES)
def test_normal_equations_equal_sparse_jacobian(problem, case):
    layout = Layout.of(problem)
    lin, anchored = _linearization(problem, case)
    hpp, hpf, hff, g_p, g_f, _ = _reference(problem, lin, layout, anchored)
    ne = normal_equations(problem, lin, layout, anchored)
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=hpf.shape[1]), rng.normal(size=hpf.shape[0])
    _close(ne.hpf_times(x), hpf @ x)  # from the blocks (the CSR matrix is not made yet)
    _close(ne.hpf_transposed_times(y), hpf.T @ y)
    diag, off = _point_block_diagonal(hpp, layout.n_points)
    assert off == 0.0
    _close(ne.hpp, diag)
    _close(point_blocks(problem, lin, anchored), diag)
    assert isinstance(ne.hpf, sp.csr_matrix) and ne.hpf.shape == hpf.shape
    assert ne.hpf.has_sorted_indices and np.all(ne.hpf.data != 0)  # no explicit zeros (SchurSystem relies on it)
    _close(ne.hpf, hpf)
    _close(ne.hff, hff)
    _close(ne.g_p, g_p)
    _close(ne.g_f, g_f)


@pytest.mark.parametrize("case", CASES)
def test_reduce_equals_dense_schur_complement(problem, case):
    layout = Layout.of(problem)
    lin, anchored = _linearization(problem, case)
    hpp, hpf, hff, _, _, _ = _reference(problem, lin, layout, anchored)
    diag, _ = _point_block_diagonal(hpp, layout.n_points)
    inv = np.linalg.inv(diag)
    w_ref = block_diagonal(inv).toarray() @ hpf
    s_ref = hff - hpf.T @ w_ref
    s_ref = 0.5 * (s_ref + s_ref.T)
    ne = normal_equations(problem, lin, layout, anchored)
    for system in (ne, NormalEquations(ne.hpp, ne.hpf, ne.hff, ne.g_p, ne.g_f)):  # with and without the blocks
        hpp_inv, w, s = reduce(system)
        _close(hpp_inv, inv)
        assert isinstance(w, sp.csr_matrix) and w.shape == hpf.shape and np.all(w.data != 0)
        _close(w, w_ref)
        _close(s, s_ref)
        assert np.array_equal(s, s.T)


def test_small_chunks_and_general_hpf(problem):
    """Chunks of a few points (padding slots), and an ``hpf`` with entries in the calibration columns."""
    layout = Layout.of(problem)
    lin, anchored = _linearization(problem, "excluded")
    ne = normal_equations(problem, lin, layout, anchored)
    inv = np.linalg.inv(ne.hpp)
    dense = ne.hpf.toarray()
    ref = dense.T @ block_diagonal(inv).toarray() @ dense
    pf = ne.point_fix_blocks()
    for chunk in (1, 5, 64):
        plan = ChunkPlan(pf.point, pf.col, pf.n_points, pf.n_blocks, chunk)
        m = plan.size  # the fix columns (the calibration columns of H_pf are empty)
        for piece in (None, 1, 5000):  # all chunks at once, one chunk at a time, a few at a time
            _close(plan.products(pf.blocks, inv, piece), ref[:m, :m])
    rng = np.random.default_rng(1)
    general = dense.copy()
    general[:, -3:] = rng.normal(size=(general.shape[0], 3)) * (rng.random((general.shape[0], 1)) < 0.05)
    system = NormalEquations(ne.hpp, sp.csr_matrix(general), ne.hff, ne.g_p, ne.g_f)
    _, w, s = reduce(system)
    w_ref = block_diagonal(inv).toarray() @ general
    s_ref = ne.hff - general.T @ w_ref
    _close(w, w_ref)
    _close(s, 0.5 * (s_ref + s_ref.T))


@pytest.mark.parametrize("case", CASES)
def test_damped_step_and_factor_schur(problem, case):
    layout = Layout.of(problem)
    lin, anchored = _linearization(problem, case)
    hpp, hpf, hff, g_p, g_f, _ = _reference(problem, lin, layout, anchored)
    h = np.block([[hpp, hpf], [hpf.T, hff]])
    g = np.concatenate([g_p, g_f])
    ne = normal_equations(problem, lin, layout, anchored)
    diag = np.concatenate([np.einsum("nii->ni", ne.hpp).ravel(), np.diag(ne.hff)])
    lam = 1e-3
    dx = damped_step(ne, diag, lam, layout.n_points)
    d = lam * np.maximum(diag, 1e-12 * max(float(diag.max()), 1.0))
    expected = -np.linalg.solve(h + np.diag(d), g)
    assert np.abs(dx - expected).max() <= 1e-8 * np.abs(expected).max()
    system = factor_schur(problem, lin, layout, anchored)
    hpp_inv, w, s = reduce(ne)
    s_inv = sla.cho_solve(sla.cho_factor(s), np.eye(s.shape[0]))
    _close(system.s_inv, 0.5 * (s_inv + s_inv.T))
    _close(system.hpp_inv, hpp_inv)
    _close(system.w, w)


def test_structure_reused_only_for_the_same_observations(problem):
    layout = Layout.of(problem)
    lin = evaluate(problem, problem.initial, True)
    a = normal_equations(problem, lin, layout)
    b = normal_equations(problem, lin, layout)
    assert a.point_fix_blocks()._plan is b.point_fix_blocks()._plan
    other = build_problem(ads40tri.simulate(ads40tri.preset("small", seed=5))[0])
    lin_o = evaluate(other, other.initial, True)
    ne_o = normal_equations(other, lin_o, Layout.of(other))
    _, hpf_o, hff_o, _, _, _ = _reference(other, lin_o, Layout.of(other), None)
    _close(ne_o.hpf, hpf_o)
    _close(ne_o.hff, hff_o)
    c = normal_equations(problem, lin, layout)
    _close(c.hpf, a.hpf)
    _close(reduce(c)[2], reduce(a)[2])


def test_inverse_spd_is_the_symmetric_inverse():
    from ads40tri.solve.elimination import inverse_spd

    rng = np.random.default_rng(11)
    a = rng.standard_normal((40, 40))
    s = a @ a.T + 40 * np.eye(40)
    inv = inverse_spd(s)
    np.testing.assert_array_equal(inv, inv.T)
    np.testing.assert_allclose(inv @ s, np.eye(40), atol=1e-12)
    assert inverse_spd(np.zeros((0, 0))).shape == (0, 0)
    with pytest.raises(np.linalg.LinAlgError):
        inverse_spd(np.array([[1.0, 2.0], [2.0, 1.0]]))


def test_inverse_point_blocks_is_numpys_inverse():
    from ads40tri.solve.normal_equations import inverse_point_blocks

    rng = np.random.default_rng(12)
    j = rng.standard_normal((500, 6, 3)) * rng.uniform(0.01, 100.0, (500, 1, 3))  # conditions up to ~1e8
    blocks = [np.einsum("nri,nrj->nij", j, j)]
    # weak directions not along the axes: one, two, and two of different weakness, under a scaling of the axes
    for eigenvalues in ((1.0, 1.0, 1e-6), (1.0, 1e-6, 1e-6), (1.0, 1e-8, 1e-8), (1.0, 1e-4, 1e-9)):
        q, _ = np.linalg.qr(rng.standard_normal((200, 3, 3)))
        a = np.einsum("nij,j,nkj->nik", q, np.array(eigenvalues), q)
        scale = 10.0 ** rng.uniform(-3.0, 3.0, (200, 3))
        blocks.append(a * scale[:, :, None] * scale[:, None, :])
    for b in blocks:
        b = 0.5 * (b + b.transpose(0, 2, 1))
        inv = inverse_point_blocks(b)
        np.testing.assert_array_equal(inv, inv.transpose(0, 2, 1))
        want = np.linalg.inv(b)
        cond = np.linalg.cond(b / np.sqrt(np.einsum("nii->ni", b)[:, :, None] * np.einsum("nii->ni", b)[:, None, :]))
        rel = np.abs(inv - want).max(axis=(1, 2)) / np.abs(want).max(axis=(1, 2))
        assert np.all(rel <= 1e-15 * cond + 1e-14), (rel / (1e-15 * cond + 1e-14)).max()
    # extreme scales of positive definite blocks: as numpy's inverse (off the diagonal too: no square underflows;
    # inverses near the largest float: no sum overflows)
    tiny_huge = np.array([np.diag([1e-150, 1.0, 1e150]), np.diag([1e-300, 1e-300, 1e-300]) + 1e-301,
                          [[1e162, 0.5, 0.0], [0.5, 1e-162, 0.0], [0.0, 0.0, 1.0]], np.diag([1e-308, 1e-308, 1.0])])
    np.testing.assert_allclose(inverse_point_blocks(tiny_huge), np.linalg.inv(tiny_huge), rtol=1e-14)
    q, _ = np.linalg.qr(rng.standard_normal((200, 3, 3)))
    wide = np.einsum("nij,nkj->nik", q * rng.uniform(0.5, 2.0, (200, 1, 3)), q)
    scale = 10.0 ** rng.uniform(-150.0, 150.0, (200, 3))
    want = np.linalg.inv(wide) / scale[:, :, None] / scale[:, None, :]  # (exact scalings of a well-conditioned one)
    wide = wide * scale[:, :, None] * scale[:, None, :]
    root = np.sqrt(np.einsum("nii->ni", want))  # (the error of each entry against sqrt(w_ii w_jj))
    assert np.all(np.abs(inverse_point_blocks(wide) - want) <= 1e-14 * root[:, :, None] * root[:, None, :])
    # blocks that are not positive definite go to numpy's inverse (made symmetric): indefinite, NaN, inf
    # (and indefinite blocks whose pivots are tiny, and random indefinite blocks)
    odd = np.array([[[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 3.0]], np.full((3, 3), np.nan), np.eye(3),
                    [[1e-20, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                    [[1.0, 0.0, 0.0], [0.0, 1e-20, 1.0], [0.0, 1.0, 1.0]], np.diag([-1e-308, 1.0, 1.0])])
    odd[2, 0, 0] = np.inf
    got = inverse_point_blocks(np.concatenate([blocks[0][:3], odd]))
    for k in (0, 3, 4, 5):
        np.testing.assert_allclose(got[3 + k], np.linalg.inv(odd[k]), rtol=1e-14, atol=1e-14)
    assert np.isnan(got[4]).all()
    with np.errstate(invalid="ignore"):
        np.testing.assert_array_equal(got[5], np.linalg.inv(odd[2]))
    np.testing.assert_allclose(got[:3], np.linalg.inv(blocks[0][:3]), rtol=1e-12)
    a = rng.standard_normal((100, 3, 3))
    indefinite = a + a.transpose(0, 2, 1)
    inv = inverse_point_blocks(indefinite)
    np.testing.assert_array_equal(inv, inv.transpose(0, 2, 1))
    np.testing.assert_allclose(inv, np.linalg.inv(indefinite), rtol=1e-10, atol=1e-12)
    # only the upper triangle is read (by numpy's inverse too)
    lower_nan = np.concatenate([blocks[0][:5], indefinite[:5]])
    lower_nan[:, [1, 2, 2], [0, 0, 1]] = np.nan
    np.testing.assert_array_equal(inverse_point_blocks(lower_nan),
                                  inverse_point_blocks(np.concatenate([blocks[0][:5], indefinite[:5]])))
    # a singular block whose pivots are positive by rounding alone raises, as with numpy
    with pytest.raises(np.linalg.LinAlgError):
        inverse_point_blocks(np.array([[[6.0, 3.0, 4.0], [3.0, 9.0, -3.0], [4.0, -3.0, 6.0]]]))
    assert inverse_point_blocks(np.zeros((0, 3, 3))).shape == (0, 3, 3)
    singular = np.zeros((2, 3, 3))
    singular[0] = np.eye(3)
    with pytest.raises(np.linalg.LinAlgError):
        inverse_point_blocks(singular)
