"""Powertrain: the vehicle and its components, and the DC-bus demand of each stage.

P_wheel -> gearbox (gear per stage for best motor efficiency, within torque and speed limits)
-> motor/inverter map eta_m(T, omega) (divide when motoring, multiply when generating;
regeneration capped by the generating envelope and the regeneration fraction) -> plus the
auxiliary load = P_D at the DC bus (architecture.md section 3). Braking the motor cannot take goes to the
friction brakes at the wheel and is counted. Traction beyond the motor's peak is an error
(VehicleLimitError) unless ``cap_demand``: then the demand is capped and the cut is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .battery import Battery
from .converter import Converter
from .errors import VehicleLimitError
from .gearbox import Gearbox
from .motor import Motor
from .supercapacitor import Supercapacitor
from .vehicle import Vehicle


@dataclass(frozen=True)
class Powertrain:
    """Everything the plant and the demand need.

    Body, gearbox, motor, both stores, converter and the auxiliary load [W]. Usually built
    from a parameter set (:meth:`ParameterSet.to_powertrain`).

    Parameters
    ----------
    vehicle : Vehicle
        The body (road load).
    gearbox : Gearbox
        Gear ratios, final drive and transmission efficiency.
    motor : Motor
        Traction motor with inverter.
    battery : Battery
        The battery pack.
    supercapacitor : Supercapacitor
        The SC bank.
    converter : Converter
        The DC/DC converter between the SC bank and the DC bus.
    auxiliary_power_w : float
        Auxiliary load at the DC bus [W], >= 0, constant over the route.
    name : str, default "powertrain"
        A label.
    sources : dict, optional
        Where each value came from, by section and key (a parameter set's sources); not
        compared.

    Raises
    ------
    InvalidParameterError
        For an ``auxiliary_power_w`` that is not a finite number >= 0.
    """

    vehicle: Vehicle
    gearbox: Gearbox
    motor: Motor
    battery: Battery
    supercapacitor: Supercapacitor
    converter: Converter
    auxiliary_power_w: float
    name: str = "powertrain"
    sources: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        object.__setattr__(
            self,
            "auxiliary_power_w",
            check.positive("auxiliary_power_w", self.auxiliary_power_w, allow_zero=True),
        )

    def demand(self, *, v, v_road, a, theta, ds, dt, cap_demand=False, stage_offset=None):
        """DC-bus demand of stages (arrays over stages).

        In each stage the gear is the one of least electric power within the motor's torque
        and speed limits (module docstring). All arguments are keyword-only.

        Parameters
        ----------
        v : numpy.ndarray
            Stage speed ds/dt [m/s] (motor speed, power = force x v).
        v_road : numpy.ndarray
            Speed for the aerodynamic drag [m/s] (equal to v except in the position-based
            "average" mode).
        a : numpy.ndarray
            Acceleration term v dv/ds [m/s2].
        theta : numpy.ndarray
            Grade [rad].
        ds : numpy.ndarray
            Stage length [m] (0: a standstill stage).
        dt : numpy.ndarray
            Stage duration [s].
        cap_demand : bool, default False
            Cap traction beyond the motor's peak instead of raising.
        stage_offset : numpy.ndarray, optional
            Stage positions [m], used in error messages.

        Returns
        -------
        dict of numpy.ndarray
            One array per stage quantity: ``P_wheel`` [W], ``P_motor`` [W] (electric, bus
            side), ``P_aux`` [W], ``P_D`` [W] (P_motor + P_aux), ``P_friction_wheel`` [W],
            ``P_cut`` [W] (wheel power cut by cap_demand), ``gear`` (index, -1 at standstill),
            ``torque`` [N m], ``speed`` [rad/s], ``efficiency`` [-], ``over_continuous``
            (bool: motor above its continuous rating).

        Raises
        ------
        VehicleLimitError
            Where a stage needs a motor speed beyond the maximum in every gear, or (without
            ``cap_demand``) more traction power than the motor's peak delivers; the message
            names the stage, its position and the shortfall.
        """
        veh, gb, mot = self.vehicle, self.gearbox, self.motor
        moving = ds > 0
        force = veh.traction_force(v_road, a, theta, moving)
        force = np.where(moving, force, 0.0)
        p_wheel = force * np.where(dt > 0, ds / dt, 0.0)
        n = p_wheel.size
        ratios = gb.total_ratios
        omega = v[:, None] * ratios[None, :] / veh.tyre_radius_m  # (n, gears)
        speed_ok = omega <= mot.max_speed_rad_s * (1 + 1e-12)
        with np.errstate(divide="ignore", invalid="ignore"):
            safe_omega = np.where(omega > 0, omega, np.inf)
        eta_t = gb.efficiency

        p_motor = np.zeros(n)
        p_fric = np.zeros(n)
        p_cut = np.zeros(n)
        gear = np.full(n, -1)
        torque = np.zeros(n)
        speed = np.zeros(n)
        eff = np.ones(n)

        # --- traction ---------------------------------------------------------------------
        drive = moving & (p_wheel > 0)
        if drive.any():
            p_shaft = p_wheel[drive] / eta_t
            om = safe_omega[drive]
            t_req = p_shaft[:, None] / om
            t_max = mot.torque_limit(om)
            ok = speed_ok[drive] & (t_req <= t_max * (1 + 1e-12))
            p_avail = np.where(speed_ok[drive], t_max * np.where(np.isfinite(om), om, 0.0), 0.0)
            best_avail = p_avail.max(axis=1)
            too_fast = ~speed_ok[drive].any(axis=1)
            if too_fast.any():
                k = int(np.flatnonzero(drive)[too_fast][0])
                where = f" at {stage_offset[k]:.0f} m" if stage_offset is not None else ""
                raise VehicleLimitError(
                    f"the vehicle cannot follow the route: stage {k}{where} runs at "
                    f"{v[k] * 3.6:.1f} km/h, where the motor would exceed its maximum speed "
                    f"{mot.max_speed_rad_s:.0f} rad/s in every gear (top speed "
                    f"{mot.max_speed_rad_s * veh.tyre_radius_m / ratios.min() * 3.6:.1f} km/h); "
                    "cap_demand caps power, not speed: change the route or the gear ratios"
                )
            short = ~ok.any(axis=1)
            if short.any():
                idx = np.flatnonzero(drive)[short]
                k = int(idx[0])
                need = float(p_wheel[k])
                have = float(best_avail[short][0] * eta_t)
                if not cap_demand:
                    where = f" at {stage_offset[k]:.0f} m" if stage_offset is not None else ""
                    raise VehicleLimitError(
                        f"the vehicle cannot follow the route: stage {k}{where} (speed "
                        f"{v[k] * 3.6:.1f} km/h) needs {need / 1e3:.1f} kW at the wheels, the "
                        f"motor delivers at most {have / 1e3:.1f} kW there (shortfall "
                        f"{(need - have) / 1e3:.1f} kW); {int(short.sum())} stages exceed the "
                        "motor's peak. Use cap_demand=true to cap the demand instead"
                    )
                # cap: the best gear at its torque limit
                p_cut_d = np.where(short, (p_shaft - best_avail) * eta_t, 0.0)
                p_shaft = np.where(short, best_avail, p_shaft)
                t_req = p_shaft[:, None] / om
                ok = speed_ok[drive] & (t_req <= t_max * (1 + 1e-9))
                p_cut[drive] = p_cut_d
            eta = mot.efficiency(t_req, np.where(np.isfinite(om), om, 0.0))
            p_elec = np.where(ok, t_req * om / np.maximum(eta, 1e-6), np.inf)
            g = np.argmin(p_elec, axis=1)
            rows = np.arange(g.size)
            p_motor[drive] = p_elec[rows, g]
            gear[drive] = g
            torque[drive] = t_req[rows, g]
            speed[drive] = om[rows, g]
            eff[drive] = eta[rows, g]

        # --- braking: the motor takes what it can, the friction brakes the rest ------------
        brake = moving & (p_wheel < 0)
        if brake.any():
            om = safe_omega[brake]
            finite_om = np.where(np.isfinite(om), om, 0.0)
            p_req = mot.regeneration_fraction * p_wheel[brake] * eta_t  # shaft, < 0
            t_gen = mot.generating_torque_limit(om)
            p_take = np.where(speed_ok[brake], np.maximum(p_req[:, None], -t_gen * finite_om), 0.0)
            t = p_take / om
            eta = mot.efficiency(t, finite_om)
            p_elec = p_take * eta
            g = np.argmin(p_elec, axis=1)
            rows = np.arange(g.size)
            p_motor[brake] = p_elec[rows, g]
            gear[brake] = np.where(p_take[rows, g] < 0, g, -1)
            torque[brake] = t[rows, g]
            speed[brake] = om[rows, g]
            eff[brake] = eta[rows, g]
            p_fric[brake] = -p_wheel[brake] + p_take[rows, g] / eta_t

        over = np.zeros(n, dtype=bool)
        spinning = speed > 0
        over[spinning] = np.abs(torque[spinning]) > mot.continuous_torque_limit(speed[spinning]) * (
            1 + 1e-9
        )
        p_aux = np.full(n, self.auxiliary_power_w)
        return {
            "P_wheel": p_wheel,
            "P_motor": p_motor,
            "P_aux": p_aux,
            "P_D": p_motor + p_aux,
            "P_friction_wheel": p_fric,
            "P_cut": p_cut,
            "gear": gear,
            "torque": torque,
            "speed": speed,
            "efficiency": eff,
            "over_continuous": over,
        }
