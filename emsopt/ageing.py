"""Battery wear: severity-weighted Ah-throughput from a published cycle-life model
(formulations/ageing.md).

The capacity loss of a graphite/LiFePO4 cell cycled at a constant C-rate ``c`` and absolute
temperature ``T`` (Wang et al., 2011, eq. 2 with table 2's pre-exponential factors):

    Q_loss [%] = B(c) exp(-(E_a - alpha c) / (R T)) A^z,

with A the Ah-throughput of the tested cell (2.2 Ah, A123 ANR26650M1), E_a = 31,700 J/mol,
alpha = 370.3 J/(mol C-rate), z = 0.55 and B(c) fitted at C/2, 2C, 6C and 10C (31,630, 21,681,
12,934, 15,512), taken linear in c between them and constant beyond. The throughput that
takes a cell from new to the end of its life (``end_of_life_loss_pct``, 20 %) at constant
conditions is then

    Gamma(c) = (Q_eol / (B(c) exp(-(E_a - alpha c) / (R T))))^(1/z)   [A h],

and the severity factor of a condition is how many times faster it consumes the life than the
nominal condition (Onori, Serrao & Rizzoni, 2016, ch. 5; Serrao et al., 2011):
sigma(c) = Gamma(c_nom) / Gamma(c). A stage of current I_B and duration dt wears the pack by

    wear [%] = Q_eol * sigma(|I_B| / Q) * |I_B| dt / (3600 Q N_nom),

with Q the pack's capacity [A h] and N_nom = Gamma(c_nom) / Q_test the equivalent full cycles
to the end of life at the nominal condition: cycling at the nominal C-rate until the
throughput reaches N_nom Q costs exactly Q_eol. The model has no SoC dependence (Wang's fit has
none) and the temperature is a parameter (no thermal model). The energy ledger is untouched:
wear is a cost, not a power.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import InvalidParameterError

GAS_CONSTANT = 8.314462618  # R [J/(mol K)]
# the prices of the economic wear weight (economic_wear_weight)
PACK_PRICE_EUR_PER_KWH = 150.0  # a replacement pack: about BloombergNEF's 2023 average, 139 USD/kWh
ENERGY_PRICE_EUR_PER_KWH = 0.25  # assumption: electricity for a depot or a household, EU 2024


@dataclass(frozen=True)
class CycleLifeModel:
    """Wang et al. (2011)'s cycle-life fit of a graphite/LiFePO4 cell, as a severity factor.

    Parameters
    ----------
    c_rates : tuple of float
        C-rates [1/h] at which the pre-exponential factor was fitted, increasing.
    pre_exponential : tuple of float
        The fitted factor B [-] at each of ``c_rates`` (Wang et al., table 2).
    activation_energy_j_mol : float
        E_a [J/mol].
    c_rate_coefficient_j_mol : float
        alpha [J/(mol C-rate)]: how the C-rate lowers the activation energy.
    exponent : float
        z [-], the power of the Ah-throughput.
    test_cell_capacity_ah : float
        Capacity of the tested cell [A h] (Wang's A is that cell's throughput).
    temperature_k : float
        Cell temperature [K].
    end_of_life_loss_pct : float
        Capacity loss at the end of life [%].
    nominal_c_rate : float
        The C-rate [1/h] whose severity is 1.

    Raises
    ------
    InvalidParameterError
        For non-positive values, unsorted C-rates or tables of different lengths.
    """

    c_rates: tuple = (0.5, 2.0, 6.0, 10.0)
    pre_exponential: tuple = (31630.0, 21681.0, 12934.0, 15512.0)
    activation_energy_j_mol: float = 31700.0
    c_rate_coefficient_j_mol: float = 370.3
    exponent: float = 0.55
    test_cell_capacity_ah: float = 2.2
    temperature_k: float = 298.15
    end_of_life_loss_pct: float = 20.0
    nominal_c_rate: float = 0.5

    def __post_init__(self):
        c = np.asarray(self.c_rates, dtype=float)
        b = np.asarray(self.pre_exponential, dtype=float)
        if c.ndim != 1 or c.size < 1 or c.shape != b.shape:
            raise InvalidParameterError(
                f"cycle life: {c.size} C-rates and {b.size} pre-exponential factors; give one "
                "factor per C-rate"
            )
        if not (np.all(np.isfinite(c)) and np.all(c >= 0) and np.all(np.diff(c) > 0)):
            raise InvalidParameterError(
                f"cycle life: C-rates {c.tolist()}: valid are finite values >= 0, increasing"
            )
        if not (np.all(np.isfinite(b)) and np.all(b > 0)):
            raise InvalidParameterError(
                f"cycle life: pre-exponential factors {b.tolist()}: valid are finite values > 0"
            )
        for key in ("activation_energy_j_mol", "exponent", "test_cell_capacity_ah",
                    "temperature_k", "end_of_life_loss_pct", "nominal_c_rate"):  # fmt: skip
            v = getattr(self, key)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    and v > 0):  # fmt: skip
                raise InvalidParameterError(f"cycle life: {key}={v!r}; valid is a number > 0")
        if not math.isfinite(self.c_rate_coefficient_j_mol):
            raise InvalidParameterError(
                f"cycle life: c_rate_coefficient_j_mol={self.c_rate_coefficient_j_mol!r}; "
                "valid is a finite number"
            )
        object.__setattr__(self, "c_rates", tuple(float(x) for x in c))
        object.__setattr__(self, "pre_exponential", tuple(float(x) for x in b))

    def _rate_factor(self, c):
        """B(c) exp(-(E_a - alpha c) / (R T)) [-]: the capacity loss per (A h)^z."""
        c = np.asarray(c, dtype=float)
        b = np.interp(c, self.c_rates, self.pre_exponential)
        rt = GAS_CONSTANT * self.temperature_k
        return b * np.exp(-(self.activation_energy_j_mol - self.c_rate_coefficient_j_mol * c) / rt)

    def capacity_loss_pct(self, c_rate, throughput_ah):
        """Wang et al.'s capacity loss [%] of the tested cell after ``throughput_ah`` of
        cycling at a constant ``c_rate``.

        Parameters
        ----------
        c_rate : float or array_like
            C-rate [1/h].
        throughput_ah : float or array_like
            Ah-throughput of the tested cell [A h].

        Returns
        -------
        float or numpy.ndarray
            Capacity lost [%].
        """
        return self._rate_factor(c_rate) * np.asarray(throughput_ah, dtype=float) ** self.exponent

    def cycles_to_end_of_life(self, c_rate):
        """Equivalent full cycles to the end of life at a constant ``c_rate``: Gamma(c) /
        Q_test, the throughput per unit of capacity [A h / A h].

        Parameters
        ----------
        c_rate : float or array_like
            C-rate [1/h].

        Returns
        -------
        float or numpy.ndarray
            Equivalent full cycles [-].
        """
        gamma = (self.end_of_life_loss_pct / self._rate_factor(c_rate)) ** (1.0 / self.exponent)
        return gamma / self.test_cell_capacity_ah

    def severity(self, c_rate):
        """sigma(c) = Gamma(c_nom) / Gamma(c) [-]: how many times faster than at the nominal
        C-rate a condition consumes the cell's life per Ah.

        Parameters
        ----------
        c_rate : float or array_like
            C-rate [1/h].

        Returns
        -------
        float or numpy.ndarray
            The severity factor (1 at ``nominal_c_rate``).
        """
        return self.cycles_to_end_of_life(self.nominal_c_rate) / self.cycles_to_end_of_life(c_rate)

    def wear_pct(self, current_a, dt_s, capacity_ah):
        """The capacity each stage costs the pack [%]: Q_eol sigma(c) abs(I) dt /
        (3600 Q N_nom), c = abs(I) / Q.

        Parameters
        ----------
        current_a : array_like
            The battery's current per stage [A] (either sign).
        dt_s : array_like
            Stage durations [s].
        capacity_ah : float
            The pack's capacity Q [A h].

        Returns
        -------
        numpy.ndarray
            Wear per stage [% of the nominal capacity].
        """
        c = np.abs(np.asarray(current_a, dtype=float)) / capacity_ah
        return self.wear_rate_coefficient() * c * self.severity(c) * np.asarray(dt_s, dtype=float)

    def wear_rate_coefficient(self) -> float:
        """K_w = Q_eol / (3600 N_nom) [% per s]: the wear rate is K_w c sigma(c) at C-rate c
        (the one place of this normalisation: wear_pct, the kernels' wear_args and the
        relaxation's minorant take it from here).

        Returns
        -------
        float
            K_w [% / s per unit of c sigma(c)].
        """
        return self.end_of_life_loss_pct / (
            3600.0 * self.cycles_to_end_of_life(self.nominal_c_rate)
        )


def economic_wear_weight(battery, pack_price_eur_per_kwh: float = PACK_PRICE_EUR_PER_KWH,
                         energy_price_eur_per_kwh: float = ENERGY_PRICE_EUR_PER_KWH) -> float:  # fmt: skip
    """The wear weight w [J per % of capacity] at which a per cent of the battery's capacity
    costs what the energy costs: the pack's replacement price spread over the capacity it may
    lose (``end_of_life_loss_pct``), over the price of a joule of energy.

    Parameters
    ----------
    battery : Battery
        The pack (its nominal energy: capacity times the open-circuit voltage at SoC 0.5).
    pack_price_eur_per_kwh : float, default PACK_PRICE_EUR_PER_KWH
        Price of a replacement pack [EUR/kWh of nominal energy].
    energy_price_eur_per_kwh : float, default ENERGY_PRICE_EUR_PER_KWH
        Price of the energy [EUR/kWh].

    Returns
    -------
    float
        w [J per %]; for the thesis bus (77 kWh at the Voc of SoC 0.5) about 8.3e9 J per %.

    Raises
    ------
    InvalidParameterError
        For a price that is not a number > 0.
    """
    for name, v in (("pack_price_eur_per_kwh", pack_price_eur_per_kwh),
                    ("energy_price_eur_per_kwh", energy_price_eur_per_kwh)):  # fmt: skip
        if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                and v > 0):  # fmt: skip
            raise InvalidParameterError(
                f"economic_wear_weight: {name}={v!r}; valid is a number > 0"
            )
    eur_per_pct = (pack_price_eur_per_kwh * battery.nominal_energy_kwh
                   / battery.cycle_life.end_of_life_loss_pct)  # fmt: skip
    return eur_per_pct / (energy_price_eur_per_kwh / 3.6e6)


def wear_price_factor(problem) -> float:
    """1 + w K_w alpha / (Voc(0.5) Q): what a watt of battery chemical power costs in the
    weighted objective at the nominal C-rate, energy and wear together [W per W], with alpha
    the slope of the wear rate's convex envelope there (wear_rate_minorant: the relaxation's
    marginal). The relaxation's multiplier of the SC energy balance grows with the weight as
    this factor does (bus-sort2 at 1 / 3 / 10 / 100 times the economic weight: 1.073 / 1.189
    / 1.594 / 6.81 against 1.060 / 1.18 / 1.60 / 7.0), so aecms's equivalence factor, SC energy
    priced in battery cost, scales by it. 1 where the wear weight is 0.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem (its battery, cycle-life model and wear weight).

    Returns
    -------
    float
        The factor (>= 1).
    """
    w = problem.wear_weight_j_per_pct
    if w == 0:
        return 1.0
    bat = problem.battery
    life = bat.cycle_life
    c_max = max(bat.max_discharge_current_a, bat.max_charge_current_a) / bat.capacity_ah
    alpha, beta = wear_rate_minorant(life, c_max)
    slope = float(alpha[np.argmax(alpha * life.nominal_c_rate + beta)])
    marginal = w * life.wear_rate_coefficient() * slope
    return 1.0 + marginal / (float(bat.ocv(0.5)) * bat.capacity_ah)


def wear_rate_minorant(model: CycleLifeModel, c_max: float, samples: int = 4001,
                       lines: int = 24):  # fmt: skip
    """Lines under the wear rate's shape f(c) = c sigma(c) on [0, c_max]: (alpha, beta) with
    f(c) >= max_m (alpha_m c + beta_m) for every c in [0, c_max], alpha_m >= 0 (a convex,
    nondecreasing minorant: formulations/ageing.md section 4).

    The lower convex hull of f sampled on a grid that holds the fitted C-rates (where f has
    kinks), its edges lowered by the largest gap a chord of the grid can leave above f: on an
    interval of width h without a kink, chord - f <= M h^2 / 8 with M the largest positive
    f'' there (f'' analytic, taken at both ends and doubled). Any subset of the hull's edges
    is still a minorant; ``lines`` of them are kept, spread along the hull.

    Parameters
    ----------
    model : CycleLifeModel
        The cells' cycle-life model.
    c_max : float
        The largest C-rate [1/h] the battery can reach (its current limits over its capacity).
    samples : int, default 4001
        Grid points.
    lines : int, default 24
        Lines kept at most.

    Returns
    -------
    alpha : numpy.ndarray
        Slopes [-] (per unit of C-rate), >= 0.
    beta : numpy.ndarray
        Intercepts [-].
    """
    c_max = float(c_max)
    kinks = [c for c in model.c_rates if 0.0 < c < c_max]
    grid = np.unique(np.concatenate([np.linspace(0.0, c_max, samples), kinks]))
    f = grid * model.severity(grid)
    # lower convex hull (monotone chain)
    hull = []
    for i in range(grid.size):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            cross = (grid[b] - grid[a]) * (f[i] - f[a]) - (f[b] - f[a]) * (grid[i] - grid[a])
            if cross > 0:
                break
            hull.pop()
        hull.append(i)
    hull = np.array(hull)
    # the chord allowance: M h^2 / 8 per grid interval, M the positive part of f'' (doubled)
    d2 = np.maximum(_second_derivative(model, grid), 0.0)
    m = 2.0 * np.maximum(d2[:-1], d2[1:])
    allowance = float(np.max(m * np.diff(grid) ** 2 / 8.0)) if grid.size > 1 else 0.0
    x0, x1 = grid[hull[:-1]], grid[hull[1:]]
    slope = (f[hull[1:]] - f[hull[:-1]]) / (x1 - x0)
    icpt = f[hull[:-1]] - slope * x0 - allowance
    keep = np.unique(np.linspace(0, slope.size - 1, min(lines, slope.size)).round().astype(int))
    alpha, beta = slope[keep], icpt[keep]
    return np.maximum(alpha, 0.0), np.where(alpha >= 0.0, beta, -allowance)


def wear_shape_knots(model: CycleLifeModel, c_max: float, samples: int):
    """(c, y): the knots of a piecewise-linear minorant of f(c) = c sigma(c) on [0, c_max], y
    <= f(c) between and at the knots, exact at the ``samples`` grid C-rates and the fitted
    ones (formulations/grid_bound.md, with the wear). On a grid interval where f is convex
    (_curvature_sign: f'' >= 0 on the whole interval, proved), f lies above both end
    tangents: a knot where they cross, at their value; where it is concave, above its chord:
    a knot at the middle, on the chord. Elsewhere f >= its chord less M h^2 / 8 (M the
    largest f'' on the interval, proved by _curvature_bounds): a knot at the middle, at the
    chord less M h^2 / 4 (the two lines from the exact ends then lie under the lowered
    chord's bound). Grid points within rounding of a fitted C-rate give way to it, and knots
    that rounding makes equal are merged, so that no piece is empty."""
    tol = 1e-9 * c_max  # C-rates closer than this are one (no sliver pieces)
    kinks = np.array([x for x in model.c_rates if tol < x < c_max - tol])
    grid = np.linspace(0.0, c_max, samples)
    if kinks.size:  # grid points within rounding of a kink give way to it
        near = np.min(np.abs(grid[:, None] - kinks[None, :]), axis=1) <= tol
        grid = grid[~near | (grid == 0.0) | (grid == c_max)]
    cg = np.unique(np.concatenate((grid, kinks)))
    f = cg * model.severity(cg)
    a, b = cg[:-1], cg[1:]
    h = b - a
    mid = 0.5 * (a + b)
    # each interval's values from its own linear piece of B (one-sided at a kink: the right)
    d1a = _first_derivative(model, a)
    d1b = _first_derivative(model, b - 1e-12 * np.maximum(h, 1.0))
    g_lo, g_hi, sig_hi = _curvature_bounds(model, a, b)
    sign = _sign_of_curvature(g_lo, g_hi)
    convex = (sign == 1) & (d1b > d1a)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = (f[1:] - f[:-1] + d1a * a - d1b * b) / (d1a - d1b)
    xc = np.where(convex, np.clip(xc, a, b), mid)
    y_tan = f[:-1] + d1a * (xc - a)
    m = sig_hi * np.maximum(g_hi, 0.0)  # the largest f'' on the interval, proved
    y_chord = 0.5 * (f[:-1] + f[1:]) - m * h * h / 4.0
    y_chord = np.where(sign == -1, 0.5 * (f[:-1] + f[1:]), y_chord)  # concave: the chord
    y = np.where(convex, np.minimum(y_tan, f[:-1] + (f[1:] - f[:-1]) * (xc - a) / h), y_chord)
    knots = np.empty(2 * cg.size - 1)
    vals = np.empty_like(knots)
    knots[0::2], vals[0::2] = cg, f
    knots[1::2], vals[1::2] = xc, y
    # a knot that rounding put on its neighbour: one knot, the lesser value (no empty pieces)
    knots, first = np.unique(knots, return_index=True)
    return knots, np.minimum.reduceat(vals, first)


def _curvature_sign(model: CycleLifeModel, a, b):
    """Per interval [a, b] (0 <= a < b, each within one linear piece of B) 1 where f = c
    sigma(c) is proved convex on it, -1 where proved concave, 0 otherwise (_curvature_bounds)."""
    g_lo, g_hi, _ = _curvature_bounds(model, a, b)
    return _sign_of_curvature(g_lo, g_hi)


def _sign_of_curvature(g_lo, g_hi):
    """1 where f'' = sigma g is proved >= 0 (g_lo >= 0), -1 where proved <= 0 (g_hi <= 0), 0
    where the bounds on g straddle 0 (sigma > 0 always)."""
    return np.where(g_lo >= 0.0, 1, np.where(g_hi <= 0.0, -1, 0))


def _curvature_bounds(model: CycleLifeModel, a, b):
    """(g_lo, g_hi, sigma_hi) per interval [a, b] (0 <= a < b, each within one linear piece of
    B): f'' = sigma g on it with g_lo <= g <= g_hi and 0 < sigma <= sigma_hi. In u = B'/B
    (monotone between its end values on the piece, as B is linear), g = 2 p (u + beta) + c
    ((p^2 - p) u^2 + 2 p^2 beta u + p^2 beta^2), bounded over the box of c and u through its
    linear term's and the quadratic's extreme values; (ln sigma)' = p (u + beta), so sigma
    <= sigma(a) exp(max(p (u_hi + beta), 0) (b - a)) (_second_derivative's notation)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    slope_b, p, beta = _b_slope(model, a)
    cr, b_fit = np.asarray(model.c_rates), np.asarray(model.pre_exponential)
    u_a = slope_b / np.interp(a, cr, b_fit)
    u_b = slope_b / np.interp(b, cr, b_fit)
    u_lo, u_hi = np.minimum(u_a, u_b), np.maximum(u_a, u_b)
    a2, a1, a0 = p * p - p, 2.0 * p * p * beta, p * p * beta * beta

    def quad(u):
        return (a2 * u + a1) * u + a0

    q_min = np.minimum(quad(u_lo), quad(u_hi))
    q_max = np.maximum(quad(u_lo), quad(u_hi))
    if a2 != 0.0:  # the vertex, where it lies in the range: the least (a2 > 0) or largest
        vertex = quad(np.clip(-a1 / (2.0 * a2), u_lo, u_hi))
        q_min, q_max = np.minimum(q_min, vertex), np.maximum(q_max, vertex)
    g_lo = 2.0 * p * (u_lo + beta) + np.minimum(a * q_min, b * q_min)
    g_hi = 2.0 * p * (u_hi + beta) + np.maximum(a * q_max, b * q_max)
    sig_hi = model.severity(a) * np.exp(np.maximum(p * (u_hi + beta), 0.0) * (b - a))
    return g_lo, g_hi, sig_hi


def _first_derivative(model: CycleLifeModel, c):
    """f'(c) of f = c sigma(c) on the linear piece of B to the right of c: sigma (1 + c p (B'/B
    + beta)) (_second_derivative's notation)."""
    phi, _, sig = _log_slopes(model, c)
    return sig * (1.0 + np.asarray(c, dtype=float) * phi)


def _second_derivative(model: CycleLifeModel, c):
    """f''(c) of f = c sigma(c), exact on each linear piece of B (one-sided at the kinks: the
    piece to the right): sigma'/sigma = p (B'/B + beta), sigma''/sigma = (sigma'/sigma)^2 -
    p (B'/B)^2, f'' = 2 sigma' + c sigma''."""
    phi, q, sig = _log_slopes(model, c)
    sig1 = sig * phi
    sig2 = sig * (phi * phi - q)
    return 2.0 * sig1 + np.asarray(c, dtype=float) * sig2


def _log_slopes(model: CycleLifeModel, c):
    """(sigma'/sigma, p (B'/B)^2, sigma) at c, on the linear piece of B to the right."""
    c = np.asarray(c, dtype=float)
    slope_b, p, beta = _b_slope(model, c)
    b = np.interp(c, np.asarray(model.c_rates), np.asarray(model.pre_exponential))
    sig = model.severity(c)
    return p * (slope_b / b + beta), p * (slope_b / b) ** 2, sig


def _b_slope(model: CycleLifeModel, c):
    """(B', p, beta): the slope of B's linear piece to the right of each c (0 outside the
    fitted C-rates), p = 1 / z and beta = alpha / (R T)."""
    c = np.asarray(c, dtype=float)
    cr, b_fit = np.asarray(model.c_rates), np.asarray(model.pre_exponential)
    i = np.clip(np.searchsorted(cr, c, side="right") - 1, 0, max(cr.size - 2, 0))
    slope_b = np.zeros_like(c)
    if cr.size > 1:
        inside = (c >= cr[0]) & (c < cr[-1])
        slope_b = np.where(inside, (b_fit[i + 1] - b_fit[i]) / (cr[i + 1] - cr[i]), 0.0)
    p = 1.0 / model.exponent
    return slope_b, p, model.c_rate_coefficient_j_mol / (GAS_CONSTANT * model.temperature_k)


def wear_args(problem) -> np.ndarray:
    """The battery wear's parameters for the kernels' stage cost (formulations/ageing.md), one
    float64 array: [w K_w, 1 / Q, p, beta, p (ln B(c_nom) + beta c_nom), m, the m fitted
    C-rates, their m factors B], with w the problem's wear weight [J per %], K_w = Q_eol /
    (3600 N_nom) [% / s], p = 1 / z and beta = alpha / (R T). None where w = 0: the kernels,
    compiled for a None argument, then carry no wear code at all (numba prunes the branch, so
    the energy-only DP keeps its vectorised rows)."""
    bat = problem.battery
    life = bat.cycle_life
    w = problem.wear_weight_j_per_pct
    if w == 0:
        return None
    k_w = life.wear_rate_coefficient()
    p = 1.0 / life.exponent
    beta = life.c_rate_coefficient_j_mol / (GAS_CONSTANT * life.temperature_k)
    b_nom = float(np.interp(life.nominal_c_rate, life.c_rates, life.pre_exponential))
    norm = p * (math.log(b_nom) + beta * life.nominal_c_rate)
    m = len(life.c_rates)
    return np.array([w * k_w, 1.0 / bat.capacity_ah, p, beta, norm, m, *life.c_rates,
                     *life.pre_exponential], dtype=float)  # fmt: skip


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def wear_cost(ib, dt, wear):
    """w times the battery's wear [J] in a stage of dt [s] at current ib [A]: w K_w c sigma(c)
    dt with c = abs(ib) / Q and sigma(c) = exp(p (ln B(c) + beta c) - p (ln B(c_nom) + beta
    c_nom)), B linear between the fitted C-rates and constant beyond (the same function as
    CycleLifeModel.wear_pct, compiled for the kernels' stage costs; ``wear`` from wear_args)."""
    c = abs(ib) * wear[1]
    m = int(wear[5])
    if c <= wear[6]:
        b = wear[6 + m]
    elif c >= wear[5 + m]:
        b = wear[5 + 2 * m]
    else:
        b = wear[5 + 2 * m]
        for t in range(m - 1):
            c0, c1 = wear[6 + t], wear[7 + t]
            if c <= c1:
                b0, b1 = wear[6 + m + t], wear[7 + m + t]
                b = b0 + (b1 - b0) * (c - c0) / (c1 - c0)
                break
    return wear[0] * c * math.exp(wear[2] * (math.log(b) + wear[3] * c) - wear[4]) * dt


def wear_cost_sym(ib, dt, problem, smoothing: float):
    """w times the battery's wear [J] in a stage as a CasADi expression for the NLP (the
    function of wear_cost, with second derivatives): abs(I_B) rounded as sqrt(I_B^2 + eps^2)
    with eps = smoothing C/100 of the pack, and B(c)'s kinks rounded over ``smoothing`` / 10
    times its shortest segment (physics.interp_sym); on bus-sort2 at 10 times the economic
    weight ten times coarser roundings left IPOPT's optimum 0.4 % above dp's objective in the
    plant, these 0.01 % below it. Both roundings raise the cost a little where they
    act; the plan found is run in the exact plant, whose objective is the one reported. 0 (a
    number) where the problem's wear weight is 0."""
    import casadi as ca

    from .physics import interp_sym

    args = wear_args(problem)
    if args is None:
        return 0.0
    life = problem.battery.cycle_life
    q = problem.battery.capacity_ah
    eps = smoothing * 0.01 * q
    c = ca.sqrt(ib * ib + eps * eps) / q
    width = 0.1 * smoothing * float(np.min(np.diff(life.c_rates))) if len(life.c_rates) > 1 else 0.0
    b = interp_sym(c, life.c_rates, life.pre_exponential, width)
    return args[0] * c * ca.exp(args[2] * (ca.log(b) + args[3] * c) - args[4]) * dt
