"""Route: profiles, grades and the bundled cycles against hand calculations."""

import numpy as np
import pytest

import emsopt


def test_grade_from_rise_over_run_uses_atan():
    route = emsopt.from_profile([0.0, 100.0], [10.0, 10.0], grade=[0.1, 0.1])
    assert route.theta_rad[0] == pytest.approx(np.arctan(0.1), rel=1e-12)
    assert route.z_m[-1] == pytest.approx(100.0 * np.sin(np.arctan(0.1)), rel=1e-12)


def test_cycle_distance_and_duration():
    route = emsopt.load_cycle("udds")
    assert route.length_m == pytest.approx(11990.4, abs=1.0)  # README of the cycles: 11.99 km
    assert route.duration_s == pytest.approx(1369.0, abs=1e-6)


def test_laps_of_a_cycle_that_starts_with_a_stop_keep_every_stop_on_its_knot():
    """A lap's first stop (the cycle's stop at its start) and the knot there (the previous
    lap's last) are sums in another order: 7 laps of VECTO urban put one 3e-11 m past the knot,
    on the pull-away, and the route was refused. Every stop is now a knot of speed 0, and the
    bundled long scenario builds (about 15,000 stages, 277 km)."""
    base = emsopt.load_cycle("vecto_urban_bus_13m")
    for laps, stop in ((7, 60.0), (7, 0.0), (13, 5.0)):
        r = base.repeated(laps, stop)
        j = np.searchsorted(r.s_m, r.stop_s_m)
        assert np.array_equal(r.s_m[j], r.stop_s_m)
        assert np.all(r.v_mps[j] == 0)
        assert r.stop_dwell_s.sum() == pytest.approx(laps * base.stop_dwell_s.sum() + laps * stop)
    problem = emsopt.load_scenario("bus-long").problem()
    assert 14_000 < problem.n < 16_000
    assert problem.stages.ds.sum() == pytest.approx(7 * base.length_m, rel=1e-9)
    assert "bus-long" in emsopt.bundled_scenarios()
    assert "bus-long" not in emsopt.bundled_scenarios(long=False)
