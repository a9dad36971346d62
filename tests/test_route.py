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
