"""Stages: road load and bus demand against hand calculations, time and position discretisations, gears, brakes, vehicle limits."""

import numpy as np
import pytest
from conftest import simple_powertrain

import emsopt
from emsopt.readers import bundled_cycles
from emsopt.stages import build_stages
from emsopt.vehicle import GRAVITY_M_S2


def test_flat_road_constant_speed_matches_drag_plus_rolling_by_hand(simple):
    v = 15.0
    route = emsopt.from_profile([0.0, 1000.0], [v, v])
    by_hand = (0.5 * 1.2 * 2.0 * 0.5 * v**2 + 2000.0 * GRAVITY_M_S2 * 0.01) * v
    for kind in ("position", "time"):
        st = build_stages(route, simple, kind=kind)
        moving = st.ds > 0
        assert np.allclose(st.P_wheel[moving], by_hand, rtol=1e-9)
        # the motor map is flat at 0.9, the gearbox lossless: P_D = P_wheel / 0.9
        assert np.allclose(st.P_D[moving], by_hand / 0.9, rtol=1e-9)


def test_climb_potential_energy_equals_m_g_dh():
    pt = simple_powertrain(cd=0.0, mu=0.0)
    dh = 50.0
    s = np.linspace(0.0, 2000.0, 41)
    z = dh * (1 - np.cos(np.pi * s / 2000.0)) / 2  # a smooth hill climb, 50 m in 2 km
    route = emsopt.from_profile(s, np.full(s.size, 10.0), elevation_m=z)
    for kind in ("position", "time"):
        st = build_stages(route, pt, kind=kind)
        energy = float((st.P_wheel * st.dt).sum())
        assert energy == pytest.approx(2000.0 * GRAVITY_M_S2 * dh, rel=1e-3)


def test_acceleration_energy_is_the_kinetic_energy():
    pt = simple_powertrain(cd=0.0, mu=0.0, delta=0.05)
    t = np.arange(0, 21.0)
    route = emsopt.from_cycle(t, t * 1.0)  # 0 -> 20 m/s at 1 m/s2
    for kind in ("position", "time"):
        st = build_stages(route, pt, kind=kind, ds=7.0)
        e = float((st.P_wheel * st.dt).sum())
        assert e == pytest.approx(0.5 * 2000.0 * 1.05 * 20.0**2, rel=1e-9)


@pytest.mark.parametrize("cycle", ["sort2", "hwfet"])
def test_time_and_position_stages_agree_on_positive_wheel_energy_at_20m(bus, car, cycle):
    pt = bus if cycle == "sort2" else car
    route = emsopt.load_cycle(cycle)
    p = build_stages(route, pt, kind="position", ds=20.0)
    t = build_stages(route, pt, kind="time", dt=1.0)
    ep, et = p.P_wheel * p.dt, t.P_wheel * t.dt
    assert ep[ep > 0].sum() == pytest.approx(et[et > 0].sum(), rel=0.01)


@pytest.mark.parametrize("cycle", bundled_cycles())
def test_time_and_position_stages_agree_on_every_cycle(bus, car, cycle):
    pt = bus if cycle.startswith(("sort", "vecto")) else car
    route = emsopt.load_cycle(cycle)
    t = build_stages(route, pt, kind="time", dt=1.0, cap_demand=True)
    et = t.P_wheel * t.dt
    p5 = build_stages(route, pt, kind="position", ds=5.0, cap_demand=True)
    e5 = p5.P_wheel * p5.dt
    assert e5[e5 > 0].sum() == pytest.approx(et[et > 0].sum(), rel=0.01)
    p20 = build_stages(route, pt, kind="position", ds=20.0, cap_demand=True)
    e20 = p20.P_wheel * p20.dt
    assert e20.sum() == pytest.approx(et.sum(), rel=2e-3)
    assert p20.dt.sum() == pytest.approx(route.duration_s, rel=1e-9)
    assert t.dt.sum() == pytest.approx(route.duration_s, rel=1e-9)
    assert p20.ds.sum() == pytest.approx(route.length_m, rel=1e-9)


def test_dwell_stages_carry_the_auxiliary_load_only(bus):
    route = emsopt.load_cycle("sort2")
    st = build_stages(route, bus, kind="position")
    dwell = st.ds == 0
    assert dwell.sum() == route.stop_s_m.size
    assert np.allclose(st.dt[dwell], route.stop_dwell_s)
    assert np.allclose(st.P_D[dwell], bus.auxiliary_power_w)
    assert np.all(st.P_wheel[dwell] == 0)


def test_average_mode_keeps_the_wheel_energy_and_uses_the_average_speed(bus):
    route = emsopt.load_cycle("sort2")
    inst = build_stages(route, bus, kind="position", dt_mode="instant")
    avg = build_stages(route, bus, kind="position", dt_mode="average")
    moving = avg.ds > 0
    assert np.allclose(avg.v[moving], route.average_speed_mps)
    assert (avg.P_wheel * avg.dt).sum() == pytest.approx((inst.P_wheel * inst.dt).sum(), rel=1e-9)


def test_gear_is_the_most_efficient_feasible_one(bus):
    st = build_stages(emsopt.load_cycle("sort2"), bus, kind="time")
    mot, gb, veh = bus.motor, bus.gearbox, bus.vehicle
    k = int(np.argmax(st.P_wheel))  # a hard traction stage
    best = np.inf
    for ratio in gb.total_ratios:
        w = st.v[k] * ratio / veh.tyre_radius_m
        tq = st.P_wheel[k] / gb.efficiency / w
        if w <= mot.max_speed_rad_s and tq <= mot.torque_limit(w):
            best = min(best, tq * w / mot.efficiency(tq, w))
    assert st.P_motor[k] == pytest.approx(best, rel=1e-12)


def test_braking_beyond_the_motor_goes_to_the_wheel_friction_brakes(simple):
    pt = simple_powertrain(peak_power=20e3)
    t = np.arange(0, 11.0)
    route = emsopt.from_cycle(t, 20.0 - 2.0 * t)  # hard braking 20 -> 0 m/s
    st = build_stages(route, pt, kind="time")
    e_wheel = -(st.P_wheel * st.dt).sum()
    e_motor_wheel = -(st.P_motor / 0.9 * st.dt).sum()  # flat map, lossless gearbox
    e_fric = (st.P_friction_wheel * st.dt).sum()
    assert e_fric > 0
    assert e_fric + e_motor_wheel == pytest.approx(e_wheel, rel=1e-9)
    assert np.all(-st.P_motor <= 20e3 * 0.9 * (1 + 1e-9))


def test_vehicle_limit_names_the_stage_and_cap_demand_reports_the_cut():
    pt = simple_powertrain(peak_power=30e3)
    t = np.arange(0, 11.0)
    route = emsopt.from_cycle(t, 2.0 * t)
    with pytest.raises(emsopt.VehicleLimitError, match=r"stage \d+.*shortfall"):
        build_stages(route, pt, kind="time")
    st = build_stages(route, pt, kind="time", cap_demand=True)
    assert st.P_cut.max() > 0
    served = st.P_wheel - st.P_cut
    assert np.all(served <= 30e3 * (1 + 1e-9))
    assert st.energy_summary()["demand_cut_J"] == pytest.approx((st.P_cut * st.dt).sum())


def test_too_fast_for_the_motor_in_every_gear_is_a_vehicle_limit(car):
    t = np.arange(0, 31.0)
    route = emsopt.from_cycle(t, np.minimum(5.0 * t, 45.0))  # 162 km/h, above the car's top speed
    for cap in (False, True):
        with pytest.raises(emsopt.VehicleLimitError, match="maximum speed"):
            build_stages(route, car, kind="time", cap_demand=cap)


def test_time_stages_get_no_sliver_from_a_rounding_remainder(bus):
    """A 1 s cycle whose timeline ends 1.67e-8 s past a whole second (issue 12: a
    17-nanosecond last stage) has whole stages only; a real remainder still gets its stage."""
    from emsopt.stages import time_kinematics

    t = np.arange(0.0, 41.0)
    t[-1] += 1.67e-8
    v = np.concatenate([np.linspace(0, 10, 11), np.full(19, 10.0), np.linspace(10, 0, 11)])
    route = emsopt.from_cycle(t, v)
    kin = time_kinematics(route, 1.0)
    assert kin["dt"].size == 40 and kin["dt"].min() >= 1.0 - 1e-12
    t[-1] = 40.25
    kin = time_kinematics(emsopt.from_cycle(t, v), 1.0)
    assert kin["dt"].size == 41 and kin["dt"][-1] == pytest.approx(0.25)


def test_position_stages_take_memory_linear_in_stages_and_stops():
    """Grid points near a point of zero speed give way to it (stages.py): found by a sorted
    search, not a stages x points matrix of distances (which took 40 GiB on a route of 1e6
    samples, issue 17). Here 50,000 stages and 2,000 such points: that matrix alone would be
    0.8 GB; the whole build stays under 150 MB, and the distances equal the matrix's."""
    import tracemalloc

    from emsopt.stages import _distance_to_nearest

    rng = np.random.default_rng(2)
    for _ in range(100):
        x = np.sort(rng.uniform(0, 100, int(rng.integers(0, 60))))
        p = np.sort(np.concatenate([rng.uniform(-10, 110, int(rng.integers(1, 30))), x[:2]]))
        ref = np.abs(x[:, None] - p[None, :]).min(axis=1) if x.size else x
        assert np.array_equal(_distance_to_nearest(x, p), ref)
    t = np.arange(300_000, dtype=float)
    v = np.abs(6.0 * np.sin(t * np.pi / 150.0))  # zero speed every 150 s: 2,000 times
    v[v < 0.05] = 0.0
    route = emsopt.from_cycle(t, v, name="many stops")
    assert np.count_nonzero(route.v_mps[1:-1] == 0) >= 1900
    powertrain = emsopt.load_parameter_set("bus").to_powertrain()
    tracemalloc.start()
    try:
        st = emsopt.build_stages(route, powertrain, kind="position", ds=20.0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert st.n > 50_000
    assert peak < 150e6, peak
