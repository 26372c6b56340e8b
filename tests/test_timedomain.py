"""Time-domain tests on the reduced modal model (cemsim.timedomain) and saved controllers (cemsim.control.saved).

Second routes: the random test against the covariance of the same discrete loop; the open-loop random covariance
against the continuous Table 3.1 analysis; ERA on free decays against the plant's identified damping (open loop)
and the loop's eigenvalues (closed loop); ERA on closed-loop H1 FRFs against the eigenvalues; the time-domain CPOT
instability against the eigenvalue gain limit; an exact one-sample delay against the Padé model; a saved controller
against the designed one.
"""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from conftest import run_cli

from cemsim.cli import main
from cemsim.errors import CemsimError, ModelFileError
from cemsim.timedomain import (
    cpot_test,
    decay_test,
    digital_loop,
    dwell_test,
    era_modes,
    frf_markov,
    frf_test,
    h1_frf,
    random_test,
)

FIRST_THREE_HZ = (1.775, 2.432, 3.042)  # Table 2.1 ID frequencies of modes 7, 8, 9


@pytest.fixture(scope="module")
def a14(a14_controller):
    return a14_controller


@pytest.fixture(scope="module")
def plant(cem_modes):
    from cemsim.control.evaluate import evaluation_plant

    return evaluation_plant(cem_modes)


@pytest.fixture(scope="module")
def intensity(cem_structure, cem_modes):
    from cemsim.openloop import open_loop_rms

    return open_loop_rms(cem_structure, modes=cem_modes)["disturbance_intensity"]


# ------------------------------------------------------------------------------------------------------------
# ERA on systems with known poles
# ------------------------------------------------------------------------------------------------------------
def two_mode_system(dt):
    w, z = 2 * np.pi * np.array([2.0, 5.0]), np.array([0.05, 0.02])
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 0], A[1, 1], A[3, 2], A[3, 3] = -w[0] ** 2, -2 * z[0] * w[0], -w[1] ** 2, -2 * z[1] * w[1]
    B = np.array([[0, 0], [1, 0.5], [0, 0], [-0.3, 1]])
    C = np.array([[1, 0, 0.4, 0], [0.2, 0, 1, 0]])
    return control.sample_system(control.ss(A, B, C, np.zeros((2, 2))), dt), w, z


def test_era_on_exact_markov_parameters_recovers_the_poles():
    dt = 1 / 50
    sysd, w, z = two_mode_system(dt)
    A, B, C = (np.asarray(x) for x in (sysd.A, sysd.B, sysd.C))
    markov = np.array([np.zeros((2, 2))] + [C @ np.linalg.matrix_power(A, k - 1) @ B for k in range(1, 200)])
    modes = era_modes(markov, dt, order=4)
    np.testing.assert_allclose(modes.freq_hz, w / (2 * np.pi), rtol=1e-8)  # |s| = omega_n
    np.testing.assert_allclose(modes.zeta, z, rtol=1e-7)


def test_h1_frf_and_era_from_random_data():
    fs = 350.0
    sysd, w, z = two_mode_system(1 / fs)
    rng = np.random.default_rng(1)
    n = 2**17
    u = rng.standard_normal((n, 2))
    y = np.asarray(control.forced_response(sysd, T=np.arange(n) / fs, U=u.T).outputs).T
    f, H = h1_frf(u, y, fs, 4096)
    exact = np.array([sysd(np.exp(2j * np.pi * fk / fs)) for fk in f[1:]])
    off_peak = np.all(np.abs(f[1:, None] - w[None] / (2 * np.pi)) > 0.5, axis=1)
    # away from the resonances (where the Hann window's leakage biases H1) the estimate is within 3 %
    assert np.max(np.abs(H[1:][off_peak] - exact[off_peak])) < 0.03 * np.max(np.abs(exact))
    modes = era_modes(frf_markov(H), 1 / fs, order=4)
    np.testing.assert_allclose(modes.freq_hz, w / (2 * np.pi), rtol=2e-3)
    np.testing.assert_allclose(modes.zeta, z, rtol=0.03)


def test_era_default_hankel_size_uses_the_data():
    """Without block counts ERA sizes its Hankel matrix from the order (10 times): three lightly damped modes at
    350 Hz come out exact (measured 6e-8; 12 blocks, the old default, left a frequency 5.9 % off and a damping of
    the wrong sign)."""
    dt, w, z = 1 / 350, 2 * np.pi * np.array([1.7, 2.4, 3.0]), np.array([0.0035, 0.0022, 0.0034])
    Ac = np.zeros((6, 6))
    for k in range(3):
        Ac[2 * k, 2 * k + 1] = 1.0
        Ac[2 * k + 1, 2 * k], Ac[2 * k + 1, 2 * k + 1] = -w[k] ** 2, -2 * z[k] * w[k]
    sysd = control.sample_system(control.ss(Ac, np.array([[0], [1], [0], [0.7], [0], [-0.4]]),
                                            np.array([[1, 0, 0.5, 0, 0.8, 0]]), 0), dt)
    A, B, C = (np.asarray(x) for x in (sysd.A, sysd.B, sysd.C))
    markov = np.array([np.zeros((1, 1))] + [C @ np.linalg.matrix_power(A, k - 1) @ B for k in range(1, 1200)])
    modes = era_modes(markov, dt, order=6)
    np.testing.assert_allclose(modes.freq_hz, w / (2 * np.pi), rtol=1e-8)
    np.testing.assert_allclose(modes.zeta, z, rtol=1e-6)


def test_era_match_pairs_poles_one_to_one_and_skips_unstable_and_noise_poles():
    from cemsim.timedomain.era import EraModes

    # 2.0 Hz: the pole that sits on the model's (peak 10), an unstable computational one (huge peak), a
    # noise pole nearer in frequency than the real one but insignificant; 2.2 Hz: a strong neighbour (peak 30)
    ident = EraModes(freq_hz=np.array([1.95, 1.99, 2.005, 2.2]), zeta=np.array([0.05, -0.01, 0.30, 0.04]),
                     peak=np.array([10.0, 1e12, 0.05, 30.0]), order=8)
    got = ident.match([(1.96, 0.05), (2.18, 0.04)])
    assert got == [(1.95, 0.05), (2.2, 0.04)]  # the old rule (largest peak within 15 %) gave 2.2 Hz to both
    # a model mode without a stable significant identified pole near it has none (not a neighbour's)
    assert np.isnan(ident.match([(3.0, 0.02)])[0][0])
    # significance: a pole whose residue is below 1 % of its window's largest is noise, even when it is the only
    # candidate near the model's pole
    noisy = EraModes(np.array([2.0, 2.1]), np.array([0.05, 0.05]), np.array([1.0, 1.0]), 4,
                     residue=np.array([0.005, 1.0]))
    assert noisy.match([(2.0, 0.05)]) == [(2.1, 0.05)]
    assert noisy.match([(2.0, 0.05)], significance=0.0) == [(2.0, 0.05)]
    # two model modes never share one identified pole
    one = EraModes(np.array([2.0]), np.array([0.05]), np.array([1.0]), 2)
    got = one.match([(1.98, 0.05), (2.03, 0.05)])
    assert got[0] == (2.0, 0.05) and np.isnan(got[1][0])


def test_era_match_keeps_a_heavily_damped_pole_beside_a_lightly_damped_one():
    """Exact data of a 50 %-damped pole at 1.8 Hz beside a 0.3 %-damped one at 2.05 Hz: both are identified and
    paired (the 50 % pole's peak is under 1 % of its neighbour's, which dropped it when significance was judged
    by the peak)."""
    dt = 1 / 50
    poles = [(1.8, 0.5), (2.05, 0.003)]
    Ac = np.zeros((4, 4))
    for k, (f, z) in enumerate(poles):
        w = 2 * np.pi * f
        Ac[2 * k, 2 * k + 1], Ac[2 * k + 1, 2 * k], Ac[2 * k + 1, 2 * k + 1] = 1.0, -w * w, -2 * z * w
    sysd = control.sample_system(control.ss(Ac, [[0], [1], [0], [1]], [[1, 0, 1, 0]], 0), dt)
    A, B, C = (np.asarray(x) for x in (sysd.A, sysd.B, sysd.C))
    markov = np.array([np.zeros((1, 1))] + [C @ np.linalg.matrix_power(A, k - 1) @ B for k in range(1, 400)])
    got = era_modes(markov, dt, order=4).match(poles)
    np.testing.assert_allclose(got, poles, rtol=1e-6)


def test_era_peak_of_an_unstable_pole_is_its_distance_from_the_unit_circle():
    """An identified pole just outside the unit circle ranks like its mirror just inside it (it had 1e12)."""
    dt, r = 0.01, 0.999
    markov = []
    for radius in (r, 1 / r):
        th = 2 * np.pi * 2.0 * dt
        A = radius * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        B, C = np.array([[1.0], [0.0]]), np.array([[1.0, 0.0]])
        markov.append(np.array([np.zeros((1, 1))] + [C @ np.linalg.matrix_power(A, k - 1) @ B for k in range(1, 60)]))
    stable, unstable = (era_modes(m, dt, order=2) for m in markov)
    assert unstable.zeta[0] < 0 < stable.zeta[0]
    assert unstable.peak[0] == pytest.approx(stable.peak[0], rel=0.01)


def test_era_rejects_ill_posed_requests():
    with pytest.raises(CemsimError, match="Markov parameters"):
        era_modes(np.zeros((10, 2)), 0.01, 2)
    with pytest.raises(CemsimError, match="needs"):
        era_modes(np.zeros((6, 2, 2)), 0.01, 4)
    with pytest.raises(CemsimError, match="rank 0"):  # no response at all: nothing to realize
        era_modes(np.zeros((10, 2, 2)), 0.01, 4)
    for order in (0, -2, 2.5):
        with pytest.raises(CemsimError, match="ERA order must be a whole number of states >= 1"):
            era_modes(np.zeros((10, 2, 2)), 0.01, order)
    rng = np.random.default_rng(0)
    one_mode = np.array([np.zeros((1, 1))] + [[[0.99 ** k * np.cos(0.3 * k)]] for k in range(1, 60)])
    exact = era_modes(one_mode, 0.01, 6)  # a single mode holds two states, not six: the order is its rank
    assert exact.order == 2 and exact.zeta[0] == pytest.approx(-np.log(0.99) / np.hypot(np.log(0.99), 0.3))
    noisy = era_modes(one_mode + 1e-6 * rng.standard_normal(one_mode.shape), 0.01, 6)
    assert noisy.order == 6 and np.isfinite(noisy.zeta).all()
    with pytest.raises(CemsimError, match="nperseg"):
        h1_frf(np.zeros((100, 1)), np.zeros((100, 1)), 350.0, 256)


# ------------------------------------------------------------------------------------------------------------
# The digital loop
# ------------------------------------------------------------------------------------------------------------
def test_exact_one_sample_delay_and_pade_loops_have_the_same_dominant_modes(plant, a14):
    from cemsim.timedomain.experiments import _model_loop_modes

    modes = {}
    for delay in ("sample", "pade"):
        loop = digital_loop(plant, a14, outputs=(), delay=delay)
        modes[delay] = _model_loop_modes(plant, a14, loop, delay, (7, 8, 9, 10, 20))
    for (m, f1, z1), (_, f2, z2) in zip(modes["sample"], modes["pade"]):
        assert f1 == pytest.approx(f2, rel=2e-3), m
        assert 100 * z1 == pytest.approx(100 * z2, abs=0.1), m


def test_open_loop_random_covariance_is_the_table_3_1_analysis(cem_structure, cem_modes, plant, a14, intensity):
    """Gain 0: the discrete loop with the discrete 1-10 Hz filter against the continuous analysis."""
    from cemsim.openloop import open_loop_rms

    ref = open_loop_rms(cem_structure, modes=cem_modes)["rms_arcsec"]
    r = random_test(plant, a14, intensity, duration_s=5.0, settle_s=0.0, gain=0.0, seed=0)
    for k, v in ref.items():
        assert r.predicted_arcsec[k] == pytest.approx(v, rel=0.01), k


def test_random_test_matches_the_covariance_of_the_same_loop(plant, a14, intensity, a14_evaluation):
    """A 1200 s record. Statistical tolerances: five 300 s records scattered by ~6 % (J_p), ~2 % (commands) and
    up to 12 % (a single y LOS, pitch bending at 5.7 % closed-loop damping); 4x longer halves that."""
    import control

    from cemsim.analysis import band_limited_noise_filter, covariance_rms

    r = random_test(plant, a14, intensity, duration_s=1200.0, seed=11)
    sim = np.array(list(r.rms_arcsec.values()))
    cov = np.array(list(r.predicted_arcsec.values()))
    assert np.sum(sim**2) == pytest.approx(np.sum(cov**2), rel=0.10)
    np.testing.assert_allclose(sim, cov, rtol=0.15)
    np.testing.assert_allclose(r.rms_volts, r.predicted_volts, rtol=0.05)
    # the 350 Hz loop's covariance is the continuous evaluation's prediction (the Table 3.2 column's route) up to
    # the discretization (measured <= 0.5 %)
    np.testing.assert_allclose(r.predicted_volts, a14_evaluation.rms_volts, rtol=0.02)
    for k, v in a14_evaluation.rms_arcsec.items():
        assert r.predicted_arcsec[k] == pytest.approx(v, rel=0.02), k
    # the simulated disturbance has the 1-10 Hz filter's RMS at the intensity (1200 s x 8 channels: ~0.4 % scatter)
    expected = float(covariance_rms(control.ss(band_limited_noise_filter(1.0, 10.0, order=4)), intensity).rms[0])
    assert r.disturbance_rms_volts == pytest.approx(expected, rel=0.02)


def test_loop_rejects_bad_input(plant, a14):
    loop = digital_loop(plant, a14, outputs=())
    with pytest.raises(CemsimError, match="shape"):
        loop.simulate(np.zeros((10, 3)))
    with pytest.raises(CemsimError, match="non-finite"):
        loop.simulate(np.full((10, 8), np.nan))
    with pytest.raises(CemsimError, match="delay"):
        digital_loop(plant, a14, delay="none")
    with pytest.raises(CemsimError, match="gain"):
        digital_loop(plant, a14, gain=-1.0)
    with pytest.raises(CemsimError, match="unknown loop output"):
        loop.output_index(["oss3_x"])


# ------------------------------------------------------------------------------------------------------------
# Dwell, decay, FRF/ERA, CPOT
# ------------------------------------------------------------------------------------------------------------
def test_dwell_is_the_open_loop_until_closure_and_reduces_the_los_after(plant, a14):
    r = dwell_test(plant, a14, FIRST_THREE_HZ)
    k = int(round(r.t_close_s * 350.0))
    np.testing.assert_allclose(r.los[:k], r.los_open_loop[:k], rtol=0, atol=1e-9 * np.abs(r.los).max())
    assert np.all(r.u[:k] == 0.0) and np.abs(r.u[k:]).max() > 0.0
    for key, closed in r.rms_closed_arcsec.items():
        assert closed < 0.8 * r.rms_open_loop_arcsec[key], key


def test_open_loop_dwell_reaches_the_plants_frequency_response(plant, a14):
    """A 300-s dwell at 1 Hz on all thrusters: the steady-state LOS amplitude (least-squares sine fit over the last
    100 s) equals the continuous plant's response to the eight equal sines, in arc-sec (the digital loop's plant
    is the exact ZOH model, whose sinc is 1 - 1.4e-5 here; no computational delay in open loop)."""
    from cemsim.timedomain.experiments import ARCSEC, LOS

    f = 1.0
    r = dwell_test(plant, a14, [f], t_excite_s=300.0, t_close_s=300.0, duration_s=300.5)
    sel = (r.t > 200.0) & (r.t < 300.0)
    basis = np.column_stack([np.sin(2 * np.pi * f * r.t[sel]), np.cos(2 * np.pi * f * r.t[sel])])
    fitted = np.linalg.lstsq(basis, r.los_open_loop[sel], rcond=None)[0]
    amplitude = np.hypot(fitted[0], fitted[1])  # arc-sec per output
    G = np.asarray(plant.with_options(delay=False).frequency_response(
        np.array([f]), [f"thruster_{j}" for j in range(1, 9)], list(LOS)).response)[:, :, 0].sum(axis=1)
    np.testing.assert_allclose(amplitude, np.abs(G) * np.sinc(f / 350.0) / ARCSEC, rtol=1e-3)  # measured 1e-5


def test_open_loop_free_decay_identifies_the_table_2_1_damping(plant, a14):
    r = decay_test(plant, a14, FIRST_THREE_HZ, gain=0.0)
    table = {7: (1.775, 0.35), 8: (2.432, 0.22), 9: (3.042, 0.34)}  # Table 2.1 ID, applied to the plant
    for row in r.modes:
        f, z = table[row["report_mode"]]
        assert row["era_hz"] == pytest.approx(f, rel=1e-3)
        assert row["era_zeta_pct"] == pytest.approx(z, rel=0.02)


def test_closed_loop_free_decay_identifies_the_loop_poles(plant, a14):
    r = decay_test(plant, a14, FIRST_THREE_HZ, gain=1.0)
    for row in r.modes:
        assert row["era_hz"] == pytest.approx(row["model_hz"], rel=5e-3)
        assert row["era_zeta_pct"] == pytest.approx(row["model_zeta_pct"], abs=0.3)
    assert r.modes[0]["model_zeta_pct"] > 5.0  # the first torsion is actively damped (Table 3.7: 14.8 %)


def test_closed_loop_frf_era_identifies_the_first_three_modes(plant, a14, intensity):
    """ERA on noisy closed-loop H1 FRFs of a 600-s random test (report §3.3.5) against the loop's eigenvalues.
    Measured (seed 3): 14.91 / 5.35 / 10.57 % against 14.82 / 5.16 / 10.41 %; with 4096-sample Welch segments the
    H1 leakage bias at the lightly damped loop modes gave 15.84 / 6.54 / 12.02 %."""
    r = frf_test(plant, a14, intensity, duration_s=600.0, seed=3)
    by = {row["report_mode"]: row for row in r.modes}
    for m, rel in ((7, 0.05), (8, 0.10), (9, 0.05)):
        assert by[m]["era_zeta_pct"] == pytest.approx(by[m]["model_zeta_pct"], rel=rel), m
        assert by[m]["era_hz"] == pytest.approx(by[m]["model_hz"], rel=1e-2), m  # measured <= 0.54 %


def test_free_decay_era_identifies_every_reproduced_controllers_loop_poles(reproduction):
    """`cemsim reproduce`'s decay tests (section 10: A1.4, HAC/LAC 1.2, HAC/PAS), HAC/PAS's two 48-50 %-damped
    poles near 1 Hz included: ERA at the record's full rank against the loop's eigenvalues (measured within 0.005
    points; at order 100 HAC/PAS's were 43 % for 48 % and none)."""
    from cemsim.reproduce import TIME_DOMAIN_CONTROLLERS

    td = json.loads((reproduction / "results.json").read_text())["time_domain"]
    for name in TIME_DOMAIN_CONTROLLERS:
        for row in td[name]["decay"]["modes"]:
            assert row["era_hz"] == pytest.approx(row["model_hz"], rel=1e-3), (name, row)
            assert row["era_zeta_pct"] == pytest.approx(row["model_zeta_pct"], abs=0.1), (name, row)


def test_cpot_time_domain_instability_at_the_eigenvalue_limit(plant, a14, intensity):
    gains = np.round(np.arange(1.8, 2.81, 0.1), 6)
    r = cpot_test(plant, a14, intensity, gains, duration_s=40.0, seed=2)
    assert r.growth[0] < 1.5  # stable gains: bounded response
    # the first scanned gain that diverges is the first one beyond the eigenvalue limit, or the next (a loop just
    # past the limit grows slowly)
    beyond = [g for g in gains if g > r.eigenvalue_limit]
    assert r.unstable_gain in beyond[:2]


# ------------------------------------------------------------------------------------------------------------
# Saved controllers
# ------------------------------------------------------------------------------------------------------------
def test_saved_controller_round_trip_runs_the_same_tests(tmp_path, plant, a14, intensity):
    from cemsim.control.saved import load_controller, save_controller

    path = tmp_path / "a14.npz"
    save_controller(a14, path)
    loaded = load_controller(path)
    assert loaded.name == a14.name and loaded.plant == "undamped" and loaded.layout is None
    assert loaded.sample_rate_hz == pytest.approx(350.0)
    for a, b in ((loaded.discrete, a14.discrete), (loaded.statespace, a14.statespace)):
        for m in "ABCD":
            np.testing.assert_array_equal(getattr(a, m), getattr(b, m))
        assert list(a.input_labels) == list(b.input_labels) and list(a.output_labels) == list(b.output_labels)
    r1 = random_test(plant, a14, intensity, duration_s=10.0, seed=5)
    r2 = random_test(plant, loaded, intensity, duration_s=10.0, seed=5)
    assert r1.rms_arcsec == r2.rms_arcsec and r1.rms_volts == r2.rms_volts


def test_saved_damped_controller_keeps_its_layout(tmp_path, a14):
    import dataclasses

    from cemsim.control.saved import load_controller, save_controller

    path = tmp_path / "pas.npz"
    save_controller(dataclasses.replace(a14, plant="damped", layout="phase2_60"), path)
    loaded = load_controller(path)
    assert (loaded.plant, loaded.layout) == ("damped", "phase2_60")


def test_saved_lvf_keeps_its_lac_role(tmp_path):
    from cemsim.control.lvf import lvf_controller
    from cemsim.control.saved import load_controller, save_controller

    path = tmp_path / "lvf.npz"
    save_controller(lvf_controller("lvf-1.1"), path)
    assert load_controller(path).role == "lac"
    # a file written before the role key reads as a controller flown on its own
    data = dict(np.load(path))
    data.pop("role")
    old = tmp_path / "old.npz"
    np.savez(old, **data)
    assert load_controller(old).role == "control"


@pytest.mark.parametrize("change, key", [
    (lambda d: d.pop("Ac"), "Ac"),
    (lambda d: d.update(A=np.full((60, 60), np.nan)), "A"),
    (lambda d: d.update(B=np.zeros((60, 3))), "A/B/C/D"),
    (lambda d: d.update(dt=np.array(-1.0)), "dt"),
    (lambda d: d.update(cemsim_controller=np.array(99)), "cemsim_controller"),
    (lambda d: d.update(outputs=np.array([f"accel_{i}" for i in range(1, 9)])), "outputs"),
    (lambda d: d.update(plant=np.array("damped"), layout=np.array("")), "layout"),
    (lambda d: d.update(name=np.array([1, 2])), "name"),
    (lambda d: d.update(role=np.array("boss")), "role"),
])
def test_bad_saved_controller_files_name_the_key(tmp_path, a14, change, key):
    from cemsim.control.saved import load_controller, save_controller

    good = tmp_path / "good.npz"
    save_controller(a14, good)
    data = dict(np.load(good))
    change(data)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    with pytest.raises(ModelFileError) as err:
        load_controller(bad)
    assert f"{bad}: {key}" in str(err.value)


def test_unreadable_saved_controller(tmp_path):
    from cemsim.control.saved import load_controller

    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    with pytest.raises(ModelFileError, match="not a readable .npz"):
        load_controller(junk)
    with pytest.raises(ModelFileError, match="no such file"):
        load_controller(tmp_path / "missing.npz")


# ------------------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------------------
def test_simulate_cli_runs_a_saved_controller(tmp_path, a14, capsys):
    from cemsim.control.saved import save_controller

    path = tmp_path / "a14.npz"
    save_controller(a14, path)
    assert main(["simulate", str(path), "--test", "decay", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [row["report_mode"] for row in out["modes"]] == [7, 8, 9]
    assert out["modes"][0]["report_table_3_7_pct"] == 14.8
    assert out["modes"][0]["era_zeta_pct"] == pytest.approx(out["modes"][0]["model_zeta_pct"], abs=0.3)
    picture = tmp_path / "dwell.png"
    assert main(["simulate", str(path), "--test", "dwell", "--plot", str(picture)]) == 0
    assert "loop closed at 10 s" in capsys.readouterr().out and picture.stat().st_size > 10_000


def test_cpot_default_scan_goes_beyond_the_eigenvalue_limit(cem_modes, plant, intensity):
    """Tuned A1.4's loop stays stable to gain 2.96: the default scan goes on past 3.0 (it stopped there and reported
    "instability at gain inf" beside an eigenvalue limit of 2.96)."""
    from cemsim.control import build_controller

    tuned = build_controller("h2-a1.4", cem_modes, tuned=True)
    r = cpot_test(plant, tuned, intensity, seed=2)
    assert 2.9 < r.eigenvalue_limit < 3.4
    assert r.eigenvalue_limit < r.unstable_gain <= r.eigenvalue_limit + 0.6 and max(r.gains) == r.unstable_gain


@pytest.mark.parametrize("argv, words", [
    (["simulate", "missing.npz"], "no such file"),
    (["simulate", "h2-nope"], "no such controller file"),
    (["simulate", "h2-a1.4", "--test", "random", "--plot", "x.png"], "--plot draws the dwell test"),
    (["simulate", "h2-a1.4", "--test", "dwell", "--plot", "x.nope"], "cannot write an image"),
    (["simulate", "h2-a1.4", "--gain", "-1"], "must be a finite number >= 0"),
    (["simulate", "h2-a1.4", "--duration", "0"], "must be a positive finite number"),
    (["simulate", "h2-a1.4", "--test", "cpot", "--gain", "2"], "--gain does not apply"),
    (["simulate", "h2-a1.4", "--test", "bogus"], "invalid choice"),
])
def test_simulate_cli_bad_input_exits_2(argv, words, capsys):
    code, out, err = run_cli(argv, capsys)
    assert code == 2 and words in err and "Traceback" not in err


@pytest.mark.parametrize("options, words", [
    (["--duration", "1e-6"], "too short"),
    (["--duration", "1e12"], "longer than the 3600 s"),
    (["--test", "cpot", "--duration", "1"], "a CPOT growth measurement needs at least 20 s"),
    (["--test", "frf", "--duration", "20"], "8 inputs from 16 Welch segments of 1024 samples needs at least 24.9 s"),
    (["--seed", "-1"], "seed must be an integer >= 0"),
])
def test_simulate_cli_record_lengths_and_seed(tmp_path, a14, options, words, capsys):
    from cemsim.control.saved import save_controller

    path = tmp_path / "a14.npz"
    save_controller(a14, path)
    code, _, err = run_cli(["simulate", str(path), *options], capsys)
    assert code == 2 and words in err and "Traceback" not in err and "Warning" not in err


def test_an_empty_npz_file_is_named(tmp_path, capsys):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    code, _, err = run_cli(["simulate", str(empty)], capsys)
    assert code == 2 and "empty.npz: not a readable .npz file" in err
    text = tmp_path / "text.npz"
    text.write_text("not arrays\n")
    code, _, err = run_cli(["simulate", str(text)], capsys)
    assert code == 2 and "text.npz: not a readable .npz file" in err and "allow_pickle" not in err
