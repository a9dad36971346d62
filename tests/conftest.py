import os

# Several pytest-xdist workers on few cores: one numba thread each. numba's default threading
# layer (workqueue) spins its threads, and two workers of two threads on two cores made a
# 4-second dp test take 87 s. Set before numba is imported (by emsopt, below).
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
import pytest
from hypothesis import settings

import emsopt
from emsopt.battery import Battery
from emsopt.converter import Converter
from emsopt.gearbox import Gearbox
from emsopt.motor import Motor
from emsopt.powertrain import Powertrain
from emsopt.supercapacitor import Supercapacitor
from emsopt.vehicle import Vehicle

# property tests are derandomized in CI (a failure there reproduces); random elsewhere
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI") == "true":
    settings.load_profile("ci")


def simple_powertrain(
    *,
    cd=0.5,
    mu=0.01,
    delta=0.05,
    mass=2000.0,
    voc=600.0,
    r=0.1,
    eta_cv=0.95,
    aux=0.0,
    sc_cells=100,
    motor_eff=None,
    peak_power=500e3,
):
    """A powertrain with SoC-independent battery, constant converter efficiency and a flat
    motor map: quantities a hand calculation can follow."""
    motor_kwargs = dict(
        peak_torque_nm=2000.0,
        peak_power_w=peak_power,
        continuous_torque_nm=1000.0,
        continuous_power_w=peak_power / 2,
        max_speed_rad_s=1000.0,
        peak_generating_power_w=peak_power,
        regeneration_fraction=1.0,
    )
    if motor_eff is None:
        motor = Motor(
            map_torque_nm=[0.0, 2000.0],
            map_speed_rad_s=[0.0, 1000.0],
            map_efficiency=np.full((2, 2), 0.9),
            **motor_kwargs,
        )
    else:
        motor = motor_eff(**motor_kwargs)
    return Powertrain(
        vehicle=Vehicle(mass, 2.0, cd, mu, 1.2, delta, 0.3),
        gearbox=Gearbox([1.0], 10.0, 1.0),
        motor=motor,
        battery=Battery(
            cells_series=1,
            cells_parallel=1,
            cell_capacity_ah=50.0,
            soc_breakpoints=[0.0, 1.0],
            cell_ocv_v=[voc, voc],
            cell_resistance_ohm=[r, r],
            max_discharge_current_a=400.0,
            max_charge_current_a=200.0,
            soc_min=0.1,
            soc_max=1.0,
        ),
        supercapacitor=Supercapacitor(sc_cells, 1, 3000.0, 0.3e-3, 2.7, 300.0, 0.25, 1.0),
        converter=Converter(100e3, [0.0, 100e3], [eta_cv, eta_cv]),
        auxiliary_power_w=aux,
    )


def one_stage_problem(pt, p_d_w, dt=2.0, soc=0.8, soc_sc=0.8, terminal="free", n=1):
    """A problem of stages at constant speed whose bus demand is p_d_w (set directly)."""
    from emsopt.stages import build_stages

    route = emsopt.from_profile([0.0, 10.0 * dt * n], [10.0, 10.0])
    st = build_stages(route, pt, kind="time", dt=dt)
    st = type(st)(**{**st.__dict__, "P_D": np.full(st.n, float(p_d_w))})
    return emsopt.PowerSplitProblem(st, pt, soc, soc_sc, terminal_sc=terminal)


@pytest.fixture
def simple():
    return simple_powertrain()


@pytest.fixture(scope="session")
def bus():
    return emsopt.load_parameter_set("bus").to_powertrain()


@pytest.fixture(scope="session")
def car():
    return emsopt.load_parameter_set("car").to_powertrain()


@pytest.fixture(scope="session")
def sort2_problem():
    return emsopt.load_scenario("bus-sort2").problem()


def unreachable_full_sc_problem():
    """The bus on a 23 s route whose SC must end full from 25 % with only 50 A of SC current
    (about 25 kW): no policy can meet the terminal condition."""
    from emsopt.readers import from_profile
    from emsopt.stages import build_stages

    ps = emsopt.load_parameter_set("bus").copy_with({"supercapacitor.Maximum current [A]": 50.0})
    pt = ps.to_powertrain()
    st = build_stages(from_profile([0.0, 40.0, 80.0], [0.0, 7.0, 0.0], name="short"), pt)
    return emsopt.PowerSplitProblem(st, pt, 0.8, 0.25, terminal_sc="full")
