"""The passes over all observations on threads: the same arrays, bit for bit, on one thread and on two.

``ads40tri.model.parallel`` runs the chunks of the sensor model, of the
normal equations' row terms and fix sums and the pieces of the Schur
products on a few threads; the results must not depend on how many. The
chunks are made small here so that a simulated block has many of them.
"""

import threading

import numpy as np
import pytest
from conftest import moved_state

import ads40tri
from ads40tri.errors import SettingsError
from ads40tri.model import parallel, sensor
from ads40tri.solve import normal_equations as ne_module
from ads40tri.solve.layout import Layout
from ads40tri.solve.normal_equations import ChunkPlan, normal_equations
from ads40tri.solve.problem import build_problem
from ads40tri.solve.residuals import evaluate

SMALL_CHUNK = 97  # observations (rows) per job: many jobs, the last one shorter
CASES = {
    "plain": dict(sim={}, switches={}),
    "self-calibration": dict(sim=dict(camera_error=True, datum_error=True, control_layout="corners+thirds"),
                             switches=dict(self_calibration=("offset_x", "offset_y", "focal"), estimate_datum=True)),
}


@pytest.fixture(scope="module", params=list(CASES))
def problem(request):
    case = CASES[request.param]
    block, _ = ads40tri.simulate(ads40tri.preset("demo", seed=5, **case["sim"]))
    if case["switches"]:
        block = ads40tri.with_switches(block, **case["switches"])
    return build_problem(block)


def _arrays(problem, monkeypatch, threads: str) -> dict[str, np.ndarray]:
    """Residuals, Jacobians, normal equations and Schur products at a moved state, on ``threads`` threads."""
    monkeypatch.setenv(parallel.THREADS_ENV, threads)
    monkeypatch.setattr(sensor, "BATCH_CHUNK", SMALL_CHUNK)
    monkeypatch.setattr(ne_module, "ROW_CHUNK", SMALL_CHUNK)
    state = moved_state(problem, np.random.default_rng(11))
    layout = Layout.of(problem)
    lin = evaluate(problem, state, True)
    ne = normal_equations(problem, lin, layout)
    pf = ne.point_fix_blocks()
    hpp_inv = np.linalg.inv(ne.hpp)
    out = {"residuals only": evaluate(problem, state, False).image_r, "r": lin.image_r, "jk": lin.image_jk,
           "jk1": lin.image_jk1, "jp": lin.image_jp, "hpp": ne.hpp, "hpf": pf.blocks, "hff": ne.hff, "g_p": ne.g_p,
           "g_f": ne.g_f}
    out["schur products"] = pf.schur_products(hpp_inv)
    plan = ChunkPlan(pf.point, pf.col, pf.n_points, pf.n_blocks)
    for piece in (1, 3000):  # one chunk at a time, a few chunks at a time
        out[f"schur piece {piece}"] = plan.products(pf.blocks, hpp_inv, piece)
    if lin.image_jx is not None:
        out["jx"] = lin.image_jx
    return out


def test_one_and_two_threads_give_identical_arrays(problem, monkeypatch):
    one = _arrays(problem, monkeypatch, "1")
    two = _arrays(problem, monkeypatch, "2")
    assert one.keys() == two.keys()
    for name in one:
        assert np.array_equal(one[name], two[name]), name
    # the pieces of the Schur products are added in the same order whatever their size
    assert np.array_equal(one["schur piece 1"], one["schur products"])
    assert np.array_equal(one["schur piece 3000"], one["schur products"])
    # nor does the size of the row chunks of the normal equations (sums over rows in the same order)
    lin = evaluate(problem, moved_state(problem, np.random.default_rng(11)), True)  # small sensor chunks still
    monkeypatch.setattr(ne_module, "ROW_CHUNK", 1 << 14)
    ne = normal_equations(problem, lin, Layout.of(problem))
    assert np.array_equal(lin.image_jk, one["jk"])
    assert np.array_equal(ne.hff, one["hff"]) and np.array_equal(ne.point_fix_blocks().blocks, one["hpf"])


def _quality_arrays(problem, monkeypatch, threads: str) -> dict[str, np.ndarray]:
    """The observation quality's image rows and the point covariances at the solution, on ``threads`` threads."""
    from ads40tri.quality import reliability
    from ads40tri.solve import elimination
    from ads40tri.solve.covariances import solution_system
    from ads40tri.solve.lm import solve

    monkeypatch.setenv(parallel.THREADS_ENV, threads)
    monkeypatch.setattr(reliability, "CHUNK_OBSERVATIONS", SMALL_CHUNK)
    monkeypatch.setattr(elimination, "PRODUCT_JOBS", 7)
    solution = solve(problem)
    system = solution_system(problem, solution)
    q = reliability.observation_quality(problem, solution, system)
    return {"aqa": q.image.aqa, "shift": q.image.point_shift_per_sigma, "points": system.point_covariances(),
            "products": system.point_products()}


def test_the_quality_rows_and_point_products_on_threads_are_those_of_one(problem, monkeypatch):
    one = _quality_arrays(problem, monkeypatch, "1")
    three = _quality_arrays(problem, monkeypatch, "3")
    for name in one:
        assert np.array_equal(one[name], three[name]), name


def test_jobs_return_in_order_and_leave_no_thread():
    before = threading.active_count()
    ran_on = []

    def job(i):
        def run():
            ran_on.append(threading.get_ident())
            return i * i
        return run

    assert parallel.run_jobs([job(i) for i in range(50)], threads=2) == [i * i for i in range(50)]
    assert threading.active_count() == before
    ran_on.clear()
    assert parallel.run_jobs([job(i) for i in range(5)], threads=1) == [0, 1, 4, 9, 16]
    assert set(ran_on) == {threading.get_ident()}  # one thread: the plain loop in the caller


def test_the_first_failing_jobs_exception_propagates():
    def fail(i):
        def run():
            raise ValueError(f"job {i}")
        return run

    jobs = [lambda: 0, fail(1), lambda: 2, fail(3)]
    for threads in (1, 2):
        with pytest.raises(ValueError, match="job 1"):
            parallel.run_jobs(jobs, threads=threads)
    consumed = []
    with pytest.raises(ValueError, match="job 1"):
        parallel.run_in_order(jobs, consumed.append, threads=2)


def test_results_are_consumed_in_order():
    before = threading.active_count()
    for threads in (1, 2, 3):
        consumed = []
        parallel.run_in_order([lambda i=i: i for i in range(23)], consumed.append, threads=threads)
        assert consumed == list(range(23))
    assert threading.active_count() == before


def test_an_exception_of_the_consumer_propagates():
    def consume(value):
        if value == 7:
            raise RuntimeError("consumed 7")

    for threads in (1, 2):
        with pytest.raises(RuntimeError, match="consumed 7"):
            parallel.run_in_order([lambda i=i: i for i in range(23)], consume, threads=threads)


def test_thread_count_from_the_environment(monkeypatch):
    monkeypatch.delenv(parallel.THREADS_ENV, raising=False)
    assert 1 <= parallel.thread_count() <= parallel.MAX_THREADS
    monkeypatch.setenv(parallel.THREADS_ENV, "1")
    assert parallel.thread_count() == 1
    monkeypatch.setenv(parallel.THREADS_ENV, "3")
    assert parallel.thread_count() == 3
    for bad in ("0", "two", "-1", "1.5"):
        monkeypatch.setenv(parallel.THREADS_ENV, bad)
        with pytest.raises(SettingsError, match=parallel.THREADS_ENV):
            parallel.thread_count()
