"""Traction motor with inverter: torque and power limits, efficiency map eta_m(T, omega)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InvalidParameterError


@dataclass(frozen=True)
class Motor:
    """Motor plus inverter (seed section 2.2.5, eqs. 2.23 and 2.24).

    The efficiency map is a grid over ``abs(torque)`` x speed, interpolated bilinearly; the same
    efficiency is used motoring (P_elec = P_mech / eta) and generating (P_elec = P_mech eta).
    Build it from a measured map, or from the parametric loss model with :meth:`from_loss_model`.

    Parameters
    ----------
    peak_torque_nm : float
        Peak (short-time) torque T_peak [N m], > 0: with ``peak_power_w`` the peak motoring
        envelope T_max(omega) = min(T_peak, P_peak / omega).
    peak_power_w : float
        Peak (short-time) motoring power P_peak [W], > 0.
    continuous_torque_nm : float
        Continuous torque T_cont [N m], 0 < T_cont <= T_peak: with ``continuous_power_w`` the
        continuous envelope; exceeding it is allowed and reported (time above the continuous
        rating), not an error.
    continuous_power_w : float
        Continuous power P_cont [W], 0 < P_cont <= P_peak.
    max_speed_rad_s : float
        Motor speed limit [rad/s], > 0.
    peak_generating_power_w : float
        Peak generating power P_gen [W], > 0: the generating envelope
        min(T_peak, P_gen / omega).
    regeneration_fraction : float
        Share of the wheel braking power the motor may take [-], in [0, 1] (driven axle,
        stability); the rest goes to the friction brakes.
    map_torque_nm : array_like
        Torque grid of the efficiency map [N m], strictly increasing.
    map_speed_rad_s : array_like
        Speed grid of the efficiency map [rad/s], strictly increasing.
    map_efficiency : array_like
        Efficiency map [-] of shape (len(map_torque_nm), len(map_speed_rad_s)), values in
        (0, 1].
    name : str, default "motor"
        A label (not compared).

    Raises
    ------
    InvalidParameterError
        For a value that is not valid (not a positive number, a continuous rating above the
        peak, a fraction outside [0, 1], a grid that does not increase, a map of the wrong
        shape or with a value outside (0, 1]); the message names the field.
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
        """Motor whose map comes from a parametric loss model.

        P_loss = k_cu T^2 + k_fe omega + k_w omega^3 + P_0, eta = T omega / (T omega + P_loss),
        tabulated on a points x points grid over [0, T_peak] x [0, omega_max]. At zero torque or
        speed, where eta -> 0, the grid holds the value of the nearest interior point, so that
        the map stays finite (P_elec -> 0 as P_mech -> 0).

        Parameters
        ----------
        copper_loss_w_per_nm2 : float
            Copper loss coefficient k_cu [W/(N m)^2], >= 0.
        iron_loss_w_s_per_rad : float
            Iron loss coefficient k_fe [W s/rad], >= 0.
        windage_loss_w_s3_per_rad3 : float
            Windage loss coefficient k_w [W s^3/rad^3], >= 0.
        constant_loss_w : float
            Constant loss P_0 [W], >= 0.
        points : int, default 41
            Grid points along each axis of the map [-].
        **limits
            The other arguments of :class:`Motor` (``peak_torque_nm``, ``peak_power_w``,
            ``continuous_torque_nm``, ``continuous_power_w``, ``max_speed_rad_s``,
            ``peak_generating_power_w``, ``regeneration_fraction``, optionally ``name``), in
            the units of the class's Parameters.

        Returns
        -------
        Motor
            The motor with the tabulated map.

        Raises
        ------
        InvalidParameterError
            For a negative or non-numeric loss coefficient, or a value of ``limits`` that the
            class refuses; the message names the field.
        """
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
        """Efficiency eta_m at (``abs(torque)``, speed), bilinear in the map.

        Parameters
        ----------
        torque_nm : float or array_like
            Motor torque [N m], any sign; its magnitude is clamped to the map's range.
        speed_rad_s : float or array_like
            Motor speed [rad/s], clamped to the map's range.

        Returns
        -------
        numpy.ndarray
            Efficiency [-], broadcast over the arguments.
        """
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
        """Peak motoring torque at a speed: min(T_peak, P_peak / omega).

        Parameters
        ----------
        speed_rad_s : float or array_like
            Motor speed omega [rad/s] (floored at 1e-9 rad/s).

        Returns
        -------
        numpy.ndarray
            Peak motoring torque [N m].
        """
        w = np.maximum(np.asarray(speed_rad_s, float), 1e-9)
        return np.minimum(self.peak_torque_nm, self.peak_power_w / w)

    def generating_torque_limit(self, speed_rad_s):
        """Peak generating torque magnitude at a speed: min(T_peak, P_gen / omega).

        Parameters
        ----------
        speed_rad_s : float or array_like
            Motor speed omega [rad/s] (floored at 1e-9 rad/s).

        Returns
        -------
        numpy.ndarray
            Peak generating torque magnitude [N m] (>= 0).
        """
        w = np.maximum(np.asarray(speed_rad_s, float), 1e-9)
        return np.minimum(self.peak_torque_nm, self.peak_generating_power_w / w)

    def continuous_torque_limit(self, speed_rad_s):
        """Continuous torque at a speed: min(T_cont, P_cont / omega).

        Parameters
        ----------
        speed_rad_s : float or array_like
            Motor speed omega [rad/s] (floored at 1e-9 rad/s).

        Returns
        -------
        numpy.ndarray
            Continuous torque [N m].
        """
        w = np.maximum(np.asarray(speed_rad_s, float), 1e-9)
        return np.minimum(self.continuous_torque_nm, self.continuous_power_w / w)
