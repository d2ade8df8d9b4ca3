"""The simulator's Gauss-Markov GPS/IMU errors (ads40tri.simulation.markov): their statistics and the truth."""

import json

import numpy as np
import pytest

import ads40tri
from ads40tri.errors import SettingsError
from ads40tri.simulation.markov import gauss_markov

TINY = dict(strip_length_m=1500.0, tie_across=4, n_check=2)


@pytest.mark.parametrize("uneven", [False, True])
def test_the_process_has_its_sigma_and_correlation_time(uneven):
    rng = np.random.default_rng(11)
    paths, n, dt, tau, sigma = 3000, 40, 0.5, 4.0, np.array([2.0, 0.5])
    t = np.arange(n) * dt
    if uneven:
        t = np.cumsum(np.r_[0.0, rng.uniform(0.25, 0.75, n - 1)])
    e = np.stack([gauss_markov(rng, t, sigma, tau) for _ in range(paths)])  # (paths, n, 2)
    var = np.mean(e**2, axis=0) / sigma**2  # per time and axis, from 3000 independent paths
    band = 4 * np.sqrt(2 / paths)  # 4 sigma of a variance estimate
    assert np.all(np.abs(var - 1) < band)
    for lag in (1, 4, 12):
        rho = np.mean(e[:, 0] * e[:, lag], axis=0) / sigma**2
        expected = np.exp(-(t[lag] - t[0]) / tau)
        assert np.all(np.abs(rho - expected) < 4 * np.sqrt(1 + expected**2) / np.sqrt(paths))  # sd of a mean of x y


def test_zero_correlation_time_is_white_noise():
    rng = np.random.default_rng(2)
    e = gauss_markov(rng, np.arange(5000) * 0.01, np.array([1.0]), 0.0)
    assert abs(np.corrcoef(e[:-1, 0], e[1:, 0])[0, 1]) < 4 / np.sqrt(5000)


def test_simulated_block_writes_its_gauss_markov_errors_to_the_truth(tmp_path):
    s = ads40tri.preset("small", seed=3, trajectory_errors="gauss-markov", gps_tau_s=20.0, imu_tau_s=40.0, **TINY)
    block, truth = ads40tri.simulate(s)
    folder = tmp_path / "block"
    ads40tri.simulate_to_folder(folder, s)
    cal = json.loads((folder / "truth" / "calibration.json").read_text())
    gm = cal["gps_imu_errors"]
    assert gm["model"] == "gauss-markov" and gm["gps_tau_s"] == 20.0 and gm["imu_tau_s"] == 40.0
    slow = np.sqrt(np.square(s.gps_sigma_m) - s.gps_white_m**2)
    np.testing.assert_allclose(gm["gps_sigma_m"], slow)
    for st in block.strips:
        t, gps, imu = truth.trajectory_errors[st.name]
        np.testing.assert_array_equal(t, st.trajectory.time_s)
        table = np.genfromtxt(folder / "truth" / f"gps_imu_errors_{st.name}.csv", delimiter=",", names=True)
        np.testing.assert_allclose(table["gps_x_m"], gps[:, 0], atol=1e-7)
        np.testing.assert_allclose(table["imu_z_deg"], np.degrees(imu[:, 2]), atol=1e-9)
    sinus, _ = ads40tri.simulate(ads40tri.preset("small", seed=3, **TINY))
    _, plain = ads40tri.simulate(ads40tri.preset("small", seed=3, **TINY))
    assert plain.trajectory_errors == {}
    assert not np.allclose(sinus.strips[0].trajectory.antenna_m, block.strips[0].trajectory.antenna_m)


def test_bad_settings_are_refused():
    with pytest.raises(SettingsError, match="trajectory_errors"):
        ads40tri.preset("small", trajectory_errors="brown")
    with pytest.raises(SettingsError, match="gps_tau_s"):
        ads40tri.preset("small", gps_tau_s=-1.0)
