"""Traction motor with inverter: torque and power limits, efficiency map eta_m(T, omega)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InvalidParameterError


@dataclass(frozen=True)
class Motor:
    """Motor plus inverter (seed section 2.2.5, eqs. 2.23 and 2.24).

    The efficiency map is a grid over |torque| x speed, interpolated bilinearly; the same
    efficiency is used motoring (P_elec = P_mech / eta) and generating (P_elec = P_mech eta).
    Build it from a measured map, or from the parametric loss model with :meth:`from_loss_model`.

    Args:
        peak_torque_nm, peak_power_w: the peak (short-time) motoring envelope
            T_max(omega) = min(T_peak, P_peak / omega).
        continuous_torque_nm, continuous_power_w: the continuous envelope; exceeding it is
            allowed and reported (time above the continuous rating), not an error.
        max_speed_rad_s: motor speed limit [rad/s].
        peak_generating_power_w: generating envelope min(T_peak, P_gen / omega) [W].
        regeneration_fraction: share of the wheel braking power the motor may take (driven axle,
            stability); the rest goes to the friction brakes.
        map_torque_nm, map_speed_rad_s: grid of the efficiency map; map_efficiency has shape
            (len(map_torque_nm), len(map_speed_rad_s)), values in (0, 1].
    """

    peak_torque_nm: float
    peak_power_w: float
    continuous_torque_nm: float
    continuous_power_w: float
    max_speed_rad_s: float
    peak_generating_power_w: float
    regeneration_fraction: float
    map_torque_nm: np.ndarray
    map_speed_rad_s: np.ndarray
    map_efficiency: np.ndarray
    name: str = field(default="motor", compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        for key in (
            "peak_torque_nm",
            "peak_power_w",
            "continuous_torque_nm",
            "continuous_power_w",
            "max_speed_rad_s",
            "peak_generating_power_w",
        ):
            set_(self, key, check.positive(f"motor {key}", getattr(self, key)))
        if self.continuous_torque_nm > self.peak_torque_nm:
            raise InvalidParameterError(
                f"motor continuous_torque_nm: {self.continuous_torque_nm} exceeds peak_torque_nm "
                f"{self.peak_torque_nm}; valid is continuous <= peak"
            )
        if self.continuous_power_w > self.peak_power_w:
            raise InvalidParameterError(
                f"motor continuous_power_w: {self.continuous_power_w} exceeds peak_power_w "
                f"{self.peak_power_w}; valid is continuous <= peak"
            )
        set_(
            self,
            "regeneration_fraction",
            check.fraction("motor regeneration_fraction", self.regeneration_fraction),
        )
        tq = check.array("motor map_torque_nm", self.map_torque_nm, increasing=True)
        sp = check.array("motor map_speed_rad_s", self.map_speed_rad_s, increasing=True)
        eta = np.asarray(self.map_efficiency, dtype=float)
        if eta.shape != (tq.size, sp.size):
            raise InvalidParameterError(
                f"motor map_efficiency: shape {eta.shape}, expected ({tq.size}, {sp.size}) "
                "(torque points x speed points)"
            )
        if not np.all(np.isfinite(eta)) or np.any(eta <= 0) or np.any(eta > 1):
            raise InvalidParameterError("motor map_efficiency: every value must be in (0, 1]")
        set_(self, "map_torque_nm", tq)
        set_(self, "map_speed_rad_s", sp)
        set_(self, "map_efficiency", eta)

    @classmethod
    def from_loss_model(
        cls,
        *,
        copper_loss_w_per_nm2: float,
        iron_loss_w_s_per_rad: float,
        windage_loss_w_s3_per_rad3: float,
        constant_loss_w: float,
        points: int = 41,
        **limits,
    ) -> "Motor":
        """Motor whose map comes from the loss model
        P_loss = k_cu T^2 + k_fe omega + k_w omega^3 + P_0, eta = T omega / (T omega + P_loss),
        tabulated on a points x points grid over [0, T_peak] x [0, omega_max]. At zero torque or
        speed, where eta -> 0, the grid holds the value of the nearest interior point, so that
        the map stays finite (P_elec -> 0 as P_mech -> 0)."""
        for key, value in (
            ("copper_loss_w_per_nm2", copper_loss_w_per_nm2),
            ("iron_loss_w_s_per_rad", iron_loss_w_s_per_rad),
            ("windage_loss_w_s3_per_rad3", windage_loss_w_s3_per_rad3),
            ("constant_loss_w", constant_loss_w),
        ):
            check.positive(f"motor {key}", value, allow_zero=True)
        t_peak = check.positive("motor peak_torque_nm", limits.get("peak_torque_nm"))
        w_max = check.positive("motor max_speed_rad_s", limits.get("max_speed_rad_s"))
        tq = np.linspace(0.0, t_peak, points)
        sp = np.linspace(0.0, w_max, points)
        T, W = np.meshgrid(tq, sp, indexing="ij")
        p_mech = T * W
        loss = (
            copper_loss_w_per_nm2 * T**2
            + iron_loss_w_s_per_rad * W
            + windage_loss_w_s3_per_rad3 * W**3
            + constant_loss_w
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            eta = p_mech / (p_mech + loss)
        eta[0, :] = eta[1, :]
        eta[:, 0] = eta[:, 1]
        eta[0, 0] = eta[1, 1]
        return cls(map_torque_nm=tq, map_speed_rad_s=sp, map_efficiency=eta, **limits)

    def efficiency(self, torque_nm, speed_rad_s):
        """eta_m at (|torque|, speed), bilinear in the map, clamped to the map's range."""
        t = np.clip(
            np.abs(np.asarray(torque_nm, float)), self.map_torque_nm[0], self.map_torque_nm[-1]
        )
        w = np.clip(
            np.asarray(speed_rad_s, float), self.map_speed_rad_s[0], self.map_speed_rad_s[-1]
        )
        tq, sp, eta = self.map_torque_nm, self.map_speed_rad_s, self.map_efficiency
        i = np.clip(np.searchsorted(tq, t, side="right") - 1, 0, tq.size - 2)
        j = np.clip(np.searchsorted(sp, w, side="right") - 1, 0, sp.size - 2)
        ft = (t - tq[i]) / (tq[i + 1] - tq[i])
        fw = (w - sp[j]) / (sp[j + 1] - sp[j])
        return (
            eta[i, j] * (1 - ft) * (1 - fw)
            + eta[i + 1, j] * ft * (1 - fw)
            + eta[i, j + 1] * (1 - ft) * fw
            + eta[i + 1, j + 1] * ft * fw
        )

    def torque_limit(self, speed_rad_s):
        """Peak motoring torque [N m] at speed: min(T_peak, P_peak / omega)."""
        w = np.maximum(np.asarray(speed_rad_s, float), 1e-9)
        return np.minimum(self.peak_torque_nm, self.peak_power_w / w)

    def generating_torque_limit(self, speed_rad_s):
        """Peak generating torque magnitude [N m] at speed: min(T_peak, P_gen / omega)."""
        w = np.maximum(np.asarray(speed_rad_s, float), 1e-9)
        return np.minimum(self.peak_torque_nm, self.peak_generating_power_w / w)

    def continuous_torque_limit(self, speed_rad_s):
        """Continuous torque [N m] at speed: min(T_cont, P_cont / omega)."""
        w = np.maximum(np.asarray(speed_rad_s, float), 1e-9)
        return np.minimum(self.continuous_torque_nm, self.continuous_power_w / w)
