"""The convex program (cvxpy): the relaxation of the plant over the route or a horizon, its
certified bound, its plan and its multipliers (formulations/convex.md 1-3)."""

from __future__ import annotations

import time
import warnings

import numpy as np

from ...errors import InfeasibleProblemError, SolverError
from ...physics import converter_bus_power
from ..policies import EnergyTrackingPolicy
from .band import battery_energy_majorant, battery_kappa, soc_band, terminal_energy
from .envelope import joint_envelope
from .majorants import converter_majorant

P0 = 1e5  # W: the unit of power inside the program
E0 = 1e6  # J: the unit of energy inside the program
GAP_RTOL = 1e-8  # Clarabel's relative gap tolerance, taken off the primal value
INACCURATE_RTOL = 1e-4  # taken off when the solver reports reduced accuracy only
# Clarabel's first try: without iterative refinement, kept only where "optimal" (Relaxation.solve)
CLARABEL_FIRST = {"iterative_refinement_enable": False}
# Clarabel's settings tried in turn where its defaults reach reduced accuracy only: more
# iterative refinement with a larger static regularisation, then more equilibration
CLARABEL_RETRIES = (
    {"iterative_refinement_max_iter": 50, "static_regularization_constant": 1e-7},
    {"equilibrate_max_iter": 50},
)
# the thinning tolerance [W] of the envelope in the SC internal power (2b'): its lines matter
# where the converter is poor at low power, and a coarse one keeps the program small (what it
# costs and saves: BENCHMARKS.md, the convex relaxation, 2026-12-16)
INTERNAL_EPS_W = 1000.0


class Relaxation:
    """The relaxation of stages ``k0 .. k0 + n - 1`` as a cvxpy problem. With ``parametric`` the
    demand, brake capacity, stage durations, initial and terminal SC energy are cvxpy
    Parameters (DPP), so the problem compiles once and is re-solved with new values (mpc)."""

    def __init__(self, problem, n: int, *, parametric: bool = False, terminal: str | None = None,
                 joint: bool = False, upper_bound_J: float = np.inf, start: int = 0,
                 block: bool = False, prices: tuple[float, float] = (0.0, 0.0),
                 z_prices: tuple[float, float] = (0.0, 0.0),
                 z_start_max_J: float = np.inf, z_start_min_J: float = -np.inf, sc_scale=None,
                 sc_scale_min: float | None = None, battery_scale=None,
                 near=None):  # fmt: skip
        """``block`` makes it one block of the decomposed bound (blocks.py, formulations/convex.md
        section 3b): stages ``start .. start + n - 1``; where start > 0 the SC energy at the
        block's start is free in the SC window and the chemical energy drawn before it free
        between ``z_start_min_J`` and ``z_start_max_J`` (band.chemical_energy_bounds); where the block ends before the route, its end energy is free in
        the window and the terminal condition is not its; ``prices`` (a, c) [J/J] add
        c E_end - a E_start to the objective, ``z_prices`` (a, c) [J/J] c W_end - a W_start,
        W the chemical energy drawn since the route's start.

        ``sc_scale`` (sizing.py, formulations/sizing.md): the SC bank's strings in parallel as
        a multiple of the problem's own (a number, or a cvxpy variable >= ``sc_scale_min``):
        its energies (window, initial, terminal) scale with it, its RC constant stays, and
        its current limit (the converter's, fixed) enters as P_int^2 <= k_i E / scale, relaxed
        for a variable scale to P_int^2 <= k_i E / scale_min and P_int^2 <= k_i E_up,1 (E /
        scale is at most the window's top of one unit). The joint envelope in the internal
        power (2b'), whose SC loss depends on the bank, is left out.

        ``battery_scale`` (sizing.py, formulations/sizing.md section 5): the battery's strings
        in parallel as a multiple of the problem's own (a number or a cvxpy variable): its
        capacity, current limits and energies scale with it, its resistance falls with it, its
        voltages stay. The battery's cone and its energy majorant are their perspectives (the
        loss P_chem^2 <= scale (Voc^2 / R) (P_chem - P_B), the majorant's lines a z + b scale),
        linear in the scale; the current limits and the wear's lines too. Not with ``joint``
        (the joint envelope and the SoC band are the battery's at one size) or ``parametric``.

        ``near`` (with ``joint``): a list of operating points, each a dict {"sc": P_sc [W],
        "internal": P_int [W]} over the program's n stages; of each stage's joint-envelope
        lines only those within ENVELOPE_NEAR_LINES of the line that holds at one of the points
        enter the program (solve_joint checks the others at the solution and adds what is
        violated). Fewer lines relax the program, so its optimum is a bound all the same."""
        import cvxpy as cp

        self.problem = problem
        self.n = n
        self.start = start
        first, last = start == 0, not block or start + n >= problem.n
        if not last:
            terminal = "free"
        sc = problem.supercapacitor
        bat = problem.battery
        conv = problem.powertrain.converter
        # a function of the converter alone, which the problem holds: built once per problem
        self.majorant = problem.cache.get("converter_majorant")
        if self.majorant is None:
            self.majorant = problem.cache.setdefault("converter_majorant",
                                                     converter_majorant(conv))  # fmt: skip
        pieces, psc_lo, psc_hi, _, _ = self.majorant
        self.kappa, self.voc_max = battery_kappa(bat, bat.soc_min, bat.soc_max)
        terminal = problem.terminal_sc if terminal is None else terminal

        def value(name, shape, val=None, nonneg=False):
            if parametric:
                return cp.Parameter(shape, name=name, nonneg=nonneg)
            return val

        # data (scaled)
        self.P_D = value("P_D", n, nonneg=False)
        self.cap = value("brake_cap", n, nonneg=True)
        self.h = value("dt_scaled", n, nonneg=True)  # dt P0 / E0
        self.e_init = value("e0", (), nonneg=True)
        self.e_term = value("e_term", (), nonneg=True)
        self.parametric = parametric
        sl = slice(start, start + n)
        if not parametric:
            st = problem.stages
            self.P_D = st.P_D[sl] / P0
            self.cap = st.brake_cap[sl] / P0
            self.h = st.dt[sl] * P0 / E0
            self.e_init = problem.e_sc_initial / E0
            self.e_term = terminal_energy(problem) / E0
        if battery_scale is not None and (joint or parametric):
            raise ValueError("Relaxation: battery_scale is not for joint or parametric programs")
        b_scale = 1.0 if battery_scale is None else battery_scale
        scale = 1.0 if sc_scale is None else sc_scale
        fixed_scale = isinstance(scale, (int, float, np.floating))
        if sc_scale is not None:
            if parametric:
                raise ValueError("Relaxation: sc_scale is not for parametric programs")
            self.e_init = self.e_init * scale
            self.e_term = self.e_term * scale

        # variables (scaled)
        self.p_int = cp.Variable(n, name="P_int")
        self.p_sc = cp.Variable(n, name="P_sc")
        self.p_cv = cp.Variable(n, name="P_cv")
        self.brake = cp.Variable(n, name="P_brake", nonneg=True)
        self.q = cp.Variable(n, name="P_chem")
        self.e = cp.Variable(n + 1, name="E_sc")
        e_min, e_max = sc.energy_min_j / E0 * scale, sc.energy_upper_j / E0 * scale
        rc = sc.esr_ohm * sc.capacitance_f
        k_sc = 2.0 * E0 / (rc * P0)  # P_int^2 <= E (P_int - P_sc) k_sc
        k_i = 2.0 * sc.max_current_a**2 * E0 / (sc.capacitance_f * P0**2)  # P_int^2 <= k_i E
        k_i_unit = k_i
        if sc_scale is not None:  # C scales with the strings, the current limit does not
            k_i = k_i / (float(scale) if fixed_scale else float(sc_scale_min))
        # the battery power as a variable, so that the Parameter 1 / (kappa P0) multiplies
        # no Parameter (P_D) in the battery cone: the program stays DPP
        p_b = cp.Variable(n, name="P_B")
        ek = self.e[:-1]
        z = k_sc * (self.p_int - self.p_sc)
        # 1 / (kappa P0): a Parameter for mpc, which takes kappa at the measured SoC
        self.inv_kp = value("inv_kappa_P0", (), nonneg=True)
        if not parametric:
            self.inv_kp = 1.0 / (self.kappa * P0)
        w = self.inv_kp * (self.q - p_b)
        self.balance = self.e[1:] == ek - cp.multiply(self.h, self.p_int)  # SC energy balance
        cons = [
            p_b == self.P_D - self.p_cv + self.brake,
            self.balance,
            self.e[0] == self.e_init if first else self.e[0] >= e_min,
            # the window at stages 1 .. n-1 (e[0] is fixed; at the end the terminal condition
            # and the window's bottom: dropping E_N <= E_max relaxes, and keeps an interior)
            self.e[1:] >= e_min,
            self.e[1:n] <= e_max,
            # SC: P_int^2 <= E z  (rotated cone, one per stage, vectorised)
            cp.SOC(ek + z, cp.vstack([2.0 * self.p_int, ek - z]), axis=0),
            # SC current limit: P_int^2 <= k_i E
            cp.SOC(ek + k_i, cp.vstack([2.0 * self.p_int, ek - k_i]), axis=0),
            *(
                []
                if sc_scale is None or fixed_scale
                else [cp.abs(self.p_int) <= np.sqrt(k_i_unit * sc.energy_upper_j / E0)]
            ),
            self.p_int <= ek * (E0 / (rc * P0)),
            # converter: P_cv <= g_hat(P_sc), SC-side range, rating
            self.p_sc >= psc_lo / P0,
            self.p_sc <= psc_hi / P0,
            cp.abs(self.p_cv) <= conv.rated_power_w / P0,
            self.brake <= self.cap,
        ]
        self.joint = bool(joint) and not parametric
        # the largest Voc over each stage's SoC band (2c) in the default program, else the
        # window's: P_chem = Voc I_B with -I_charge <= I_B <= I_discharge
        voc_k = np.full(n, self.voc_max)
        if self.joint:
            s_lo, s_hi = soc_band(problem, upper_bound_J)  # cached per problem and upper bound
            voc_k = battery_kappa(bat, s_lo[sl], s_hi[sl])[1]
        cons += [
            self.q >= -voc_k * bat.max_charge_current_a / P0 * b_scale,
            self.q <= voc_k * bat.max_discharge_current_a / P0 * b_scale,
        ]
        self.energy_aware = False
        lines = None if parametric else battery_energy_majorant(bat, problem.soc_batt_initial)
        if lines is None:
            # battery: P_B <= P_chem - kappa P_chem^2, i.e. P_chem^2 <= w * 1
            cons.append(cp.SOC(w + b_scale, cp.vstack([2.0 * self.q, w - b_scale]), axis=0))
        else:  # (implies the window-wide kappa: M(z) <= 1 / kappa)
            # the battery's loss through the chemical energy drawn so far (see
            # battery_energy_majorant): P_chem^2 <= (P_chem - P_B) t, t <= lines(z) / P0
            a_z, b_z, z_min = lines
            t0 = float(np.max(b_z)) / P0  # the scale of Voc^2 / R in P0: keeps the cone balanced
            self.z = cp.Variable(n + 1, name="W_chem")  # MJ drawn since the start
            t = cp.Variable(n, name="Voc2_over_R_scaled", nonneg=True)  # (Voc^2 / R) / (P0 t0)
            y = t0 * (self.q - p_b)
            self.z_chain = self.z[1:] == self.z[:-1] + cp.multiply(self.h, self.q)
            cons += [
                self.z[0] == 0.0 if first else self.z[0] <= z_start_max_J / E0,
                *(
                    []
                    if first or not np.isfinite(z_start_min_J)
                    else [self.z[0] >= z_start_min_J / E0]
                ),
                self.z_chain,
                self.z >= z_min / E0 * b_scale,
                cp.SOC(y + t, cp.vstack([2.0 * self.q, y - t]), axis=0),
            ]
            for a_m, b_m in zip(a_z, b_z):
                cons.append(t <= (a_m * E0 * self.z[:-1] + b_m * b_scale) / (P0 * t0))
            self.energy_aware = True
        for kind, a_m, c_m in pieces:  # P_cv <= each piece of g_hat (scaled by P0)
            if kind == "line":
                cons.append(self.p_cv <= a_m * self.p_sc + c_m / P0)
                continue
            # the concave pieces through their inverses, which are convex and well scaled:
            # P_cv <= b x / (1 + sigma x)  <=>  P_cv / (b - sigma P_cv) <= x, written as
            # P_cv / b + (sigma / b) u <= x with u >= P_cv^2 / (b - sigma P_cv) (a rotated
            # cone); P_cv <= (sqrt(b^2 + 4 sigma x) - b) / (2 sigma)  <=>  sigma P_cv^2 + b P_cv
            # <= x. Both maps are increasing on the converter's range.
            sig = c_m * P0
            if kind == "dis":
                u = cp.Variable(n, name="P_cv_dis_aux")
                zz = a_m - sig * self.p_cv
                cons += [
                    cp.SOC(u + zz, cp.vstack([2.0 * self.p_cv, u - zz]), axis=0),
                    self.p_cv / a_m + (sig / a_m) * u <= self.p_sc,
                ]
            else:
                cons.append(sig * cp.square(self.p_cv) + a_m * self.p_cv <= self.p_sc)
        if terminal in ("sustain", "full"):
            cons.append(self.e[n] >= self.e_term)
        self.terminal = terminal
        obj = self.h @ self.q  # chemical energy [MJ]
        c_i = problem.current_weight
        self.envelope = {}  # coordinate -> the lines (rows, a, b) the program left out (near)
        self.near = near if self.joint and near else None
        near = self.near
        if self.joint:  # P_chem >= the per-stage convexified battery-through-converter cost
            window = (start, start + n) if block else None
            rows, a_j, b_j = joint_envelope(problem, upper_bound_J=upper_bound_J, stages=window)
            keep = (rows >= start) & (rows < start + n)
            rows, a_j, b_j = rows[keep] - start, a_j[keep], b_j[keep]
            sel = _near_lines(rows, a_j, b_j, near, "sc")
            self.envelope["sc"] = (rows[~sel], a_j[~sel], b_j[~sel])
            cons.append(self.q[rows[sel]] >= cp.multiply(a_j[sel], self.p_sc[rows[sel]])
                        + b_j[sel] / P0)  # fmt: skip
        if self.joint and sc_scale is None:
            # the same in the SC internal power, the SC's loss at its largest energy (2b')
            window = (start, start + n) if block else None
            rows, a_j, b_j = joint_envelope(problem, eps_w=INTERNAL_EPS_W,
                                            upper_bound_J=upper_bound_J,
                                            coordinate="internal", stages=window)  # fmt: skip
            keep = (rows >= start) & (rows < start + n)
            rows, a_j, b_j = rows[keep] - start, a_j[keep], b_j[keep]
            sel = _near_lines(rows, a_j, b_j, near, "internal")
            self.envelope["internal"] = (rows[~sel], a_j[~sel], b_j[~sel])
            cons.append(self.q[rows[sel]] >= cp.multiply(a_j[sel], self.p_int[rows[sel]])
                        + b_j[sel] / P0)  # fmt: skip
        if c_i > 0:  # c_I I^2 = c_I (P_chem / Voc)^2 >= c_I (P_chem / Voc_max,k)^2
            obj = obj + cp.sum(cp.multiply(c_i * P0 / voc_k**2 * self.h, cp.square(self.q)))
        self.wear = wear_power(problem, self.q, voc_k, cons, b_scale)
        if self.wear is not None:
            obj = obj + self.h @ self.wear
        # a block of the decomposed bound: its ends (see the docstring)
        if not first:
            cons.append(self.e[0] <= e_max)
        if not last:
            cons.append(self.e[n] <= e_max)
        if prices[0] or prices[1]:
            obj = obj + prices[1] * self.e[n] - prices[0] * self.e[0]
        if (z_prices[0] or z_prices[1]) and self.energy_aware:
            obj = obj + z_prices[1] * self.z[n] - z_prices[0] * self.z[0]
        self.cp_problem = cp.Problem(cp.Minimize(obj), cons)

    def data_values(self, p_d, brake_cap, dt, e0, e_term, kappa) -> dict:
        """The parameters' values of a parametric program, in the program's units (for
        ``CompiledProgram.solve(values)``, which takes them without cvxpy's checks).

        Parameters
        ----------
        p_d, brake_cap : array_like
            Demand and brake capacity of the horizon's stages [W] (length n).
        dt : array_like
            Their durations [s] (pad with dt = 0 beyond the route's end).
        e0, e_term : float
            Initial and terminal SC energy [J].
        kappa : float
            The battery's R / Voc^2 at the measured SoC [1/W].

        Returns
        -------
        dict
            cvxpy Parameter -> value.
        """
        return {
            self.P_D: np.asarray(p_d, dtype=float) / P0,
            self.cap: np.asarray(brake_cap, dtype=float) / P0,
            self.h: np.asarray(dt, dtype=float) * P0 / E0,
            self.e_init: max(e0 / E0, 0.0),
            self.e_term: max(e_term / E0, 0.0),
            self.inv_kp: 1.0 / (kappa * P0),
        }

    def set_data(self, p_d, brake_cap, dt, e0, e_term, kappa):
        """Set the parameters' values (parametric programs; arguments as ``data_values``)."""
        for param, val in self.data_values(p_d, brake_cap, dt, e0, e_term, kappa).items():
            param.value = val

    def solve(self, solver: str = "CLARABEL", **settings):
        """Solve the program; (status, seconds). Clarabel first runs without iterative
        refinement (CLARABEL_FIRST), whose result is kept only where it is "optimal"; else
        with its defaults. Where Clarabel with its default settings reports reduced accuracy
        only, it is solved again with the settings of
        CLARABEL_RETRIES in turn until one reaches full accuracy (the family's seed 39:
        optimal_inaccurate by default, optimal with more iterative refinement); the status
        returned is that of the last solve. Infeasibility is raised (a proof that the problem
        has no feasible trajectory), other failures are SolverError."""
        t0 = time.perf_counter()
        self.solver_name = solver
        ladder = [settings]
        if solver == "CLARABEL" and not settings:
            # first without iterative refinement (about 40 % less solver time), kept only
            # where it reaches full accuracy: Clarabel's termination tests the iterates
            # themselves, so "optimal" certifies the same gap either way
            ladder = [CLARABEL_FIRST, settings, *CLARABEL_RETRIES]
        for i, opts in enumerate(ladder):
            first_try = opts is CLARABEL_FIRST
            try:
                with warnings.catch_warnings():
                    if i < len(ladder) - 1:  # cvxpy's "may be inaccurate": handled here
                        warnings.filterwarnings("ignore", "Solution may be inaccurate")
                    # a new solver each try: cvxpy's cached one (warm_start) would keep the
                    # settings of the try before and take only those given here
                    self.cp_problem.solve(solver=solver, warm_start=False, **opts)
            except Exception as exc:  # cvxpy.SolverError and solver-specific failures
                if first_try:
                    continue
                raise SolverError(f"convex: solver {solver} failed: {exc}") from None
            if first_try and self.cp_problem.status != "optimal":
                continue  # anything short of full accuracy: the defaults decide
            if self.cp_problem.status != "optimal_inaccurate":
                break
        status = self.cp_problem.status
        if status in ("infeasible", "infeasible_inaccurate"):
            raise InfeasibleProblemError(
                f"convex: solver {solver} reports the relaxation {status}; since every plant "
                f"trajectory is feasible for it, the problem '{self.problem.name}' itself has no "
                "feasible trajectory (check the terminal condition, the windows and the limits)"
            )
        if status not in ("optimal", "optimal_inaccurate"):
            raise SolverError(f"convex: solver {solver} returned status '{status}'")
        return status, time.perf_counter() - t0

    def operating_point(self) -> dict:
        """The solution's SC terminal and internal power per stage [W] (a point for ``near``)."""
        return {"sc": self.p_sc.value * P0, "internal": self.p_int.value * P0}

    def envelope_violation(self) -> float:
        """The largest violation [W] at the solution of the joint-envelope lines the program
        left out (``near``; 0 where it left none out)."""
        q = self.q.value * P0
        point = self.operating_point()
        worst = 0.0
        for coord, (rows, a_j, b_j) in self.envelope.items():
            if rows.size:
                worst = max(worst, float(np.max(a_j * point[coord][rows] + b_j - q[rows])))
        return worst

    def slack(self):
        """Largest slack [W] of each relaxed relation at the solution: how far the relaxed
        system wastes power compared with the plant's equalities."""
        conv = self.problem.powertrain.converter
        sc = self.problem.supercapacitor
        p_int, p_sc, p_cv = (v.value * P0 for v in (self.p_int, self.p_sc, self.p_cv))
        e = self.e.value[:-1] * E0
        q = self.q.value * P0
        p_b = (np.asarray(self.P_D.value if self.parametric else self.P_D)
               - self.p_cv.value + self.brake.value) * P0  # fmt: skip
        sc_slack = (
            p_int - sc.esr_ohm * sc.capacitance_f * p_int**2 / (2.0 * np.maximum(e, 1.0)) - p_sc
        )
        p_bp, eta, _ = conv.kernel_args()
        g = np.array([converter_bus_power(x, p_bp, eta) for x in p_sc])
        cv_slack = g - p_cv
        bat_slack = q - self.kappa * q**2 - p_b
        return {
            "sc_W": float(np.max(sc_slack)),
            "converter_W": float(np.max(cv_slack)),
            "battery_W": float(np.max(bat_slack)),
            "converter_J": float(
                np.sum(
                    np.maximum(cv_slack, 0)
                    * self.problem.stages.dt[self.start : self.start + self.n]
                )
            ),
        }


def wear_power(problem, p_chem, voc, cons, scale=1.0):
    """The battery's weighted wear rate as a convex program's variable (in P0), or None where
    the problem's wear weight is 0: w sigma(c) |I_B| Q_eol / (3600 Q N_nom) with c = |I_B| / Q,
    through lines under the convex envelope of c sigma(c) (ageing.wear_rate_minorant, slopes
    >= 0) at |I_B| >= |P_chem| / Voc (formulations/ageing.md section 4). ``p_chem``: the
    chemical power variable (scaled by P0); ``voc``: the largest open-circuit voltage [V] per
    stage (or one for all), which makes the minorant a bound; the constraints are appended to
    ``cons``. Constants only: the program stays DPP (mpc). ``scale``: the battery's strings as a
    multiple of the problem's (a number or a cvxpy variable; the wear weight, a price per % of
    the pack, scales with them too): w s sigma(c) c with c = |I_B| / (s Q) is the perspective,
    whose lines are w (a |I_B| / Q + b s)."""
    import cvxpy as cp

    from ...ageing import wear_rate_minorant

    w_wear = problem.wear_weight_j_per_pct
    if not w_wear > 0:
        return None
    bat = problem.battery
    life = bat.cycle_life
    c_max = max(bat.max_discharge_current_a, bat.max_charge_current_a) / bat.capacity_ah
    alpha, beta = wear_rate_minorant(life, c_max)
    coef = w_wear * life.wear_rate_coefficient() / P0  # the wear as a power, in P0
    wear = cp.Variable(p_chem.shape, name="wear_power", nonneg=True)
    c_of_q = P0 / (np.asarray(voc, dtype=float) * bat.capacity_ah)  # C-rate per |P_chem| / P0
    abs_q = cp.abs(p_chem)
    for a_m, b_m in zip(alpha, beta):
        cons.append(wear >= cp.multiply(coef * a_m * c_of_q, abs_q) + coef * b_m * scale)
    return wear


#: lines of each stage's joint envelope kept on each side of the one that holds at a known
#: operating point (Relaxation's ``near``; solve_joint adds the others where violated)
ENVELOPE_NEAR_LINES = 2
#: a left-out line violated by more than this [W] at the solution is added (solve_joint)
ENVELOPE_VIOLATION_W = 1e-3
#: programs solved with some lines left out before the one with all of them (solve_joint)
ENVELOPE_ROUNDS = 3


def _near_lines(rows, a_j, b_j, near, coord):
    """Mask of the lines (rows grouped by stage, each stage's in order of slope) within
    ENVELOPE_NEAR_LINES of the line that holds at one of the points ``near`` (all lines where
    ``near`` is None)."""
    keep = np.zeros(rows.size, dtype=bool)
    if near is None:
        keep[:] = True
        return keep
    if rows.size == 0:
        return keep
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    ends = np.r_[starts[1:], rows.size]
    w = ENVELOPE_NEAR_LINES
    for point in near:
        v = a_j * point[coord][rows] + b_j
        # the first line that holds the stage's largest value, per stage (a stable argmax)
        top = np.maximum.reduceat(v, starts)
        first = np.where(v == np.repeat(top, ends - starts), np.arange(rows.size), rows.size)
        m = np.minimum.reduceat(first, starts)
        lo = np.maximum(m - w, starts)
        hi = np.minimum(m + w + 1, ends)
        marks = np.zeros(rows.size + 1, dtype=np.int64)
        np.add.at(marks, lo, 1)
        np.add.at(marks, hi, -1)
        keep |= np.cumsum(marks[:-1]) > 0
    return keep


def solve_joint(make, near, solver: str = "CLARABEL", solve=None):
    """The joint program ``make(near)`` (a Relaxation) solved with the envelope's lines near
    the operating points ``near`` only; where a left-out line is violated at the solution by
    more than ENVELOPE_VIOLATION_W, again with the lines near that solution too, and after
    ENVELOPE_ROUNDS such programs (or where one fails with a SolverError) with all lines. With no line violated the optimum is the
    whole program's (a point of the smaller program that keeps every line solves the whole
    one); any program solved is a relaxation of it, so its optimum is a bound either way. On
    bus-vecto-urban the relaxation alone's solution as the point leaves 5 of 37 lines a
    stage, one program, Clarabel's time 1.34 -> 0.61 s (BENCHMARKS.md). Returns the solved
    Relaxation (``rounds``: the programs solved, ``solve_s``: their time [s]). ``solve``: how
    each program is solved (a function of the Relaxation; default its ``solve(solver)``)."""
    points = list(near) if near else []
    seconds = 0.0
    rounds = 0
    while True:
        rounds += 1
        full = not points or rounds > ENVELOPE_ROUNDS
        relax = make(None if full else points)
        t0 = time.perf_counter()
        try:
            relax.solve(solver) if solve is None else solve(relax)
        except SolverError:
            # a smaller program that fails says nothing of the whole one: solve that
            # (infeasibility is raised: a relaxation of it that is infeasible proves it so)
            if full:
                raise
            seconds += time.perf_counter() - t0
            points, rounds = [], ENVELOPE_ROUNDS
            continue
        seconds += time.perf_counter() - t0
        relax.rounds, relax.solve_s = rounds, seconds
        if full or relax.envelope_violation() <= ENVELOPE_VIOLATION_W:
            return relax
        points.append(relax.operating_point())
        relax = None  # the next program is built without this one in memory


def lower_bound(problem, solver: str = "CLARABEL", joint: bool = True) -> float:
    """The relaxation's certified lower bound [J] on the objective of every feasible policy
    (cached per problem); ``joint`` adds the per-stage joint envelope of battery and converter
    on the SoC band of the trajectories no worse than the plain relaxation's simulated plan
    (tighter, slower: joint_envelope, soc_band, plan_upper_bound)."""
    key = ("convex_lower_bound", solver, bool(joint))
    if key not in problem.cache:
        j_ub = plan_upper_bound(problem, solver) if joint else np.inf
        try:
            relax = solve_joint(
                lambda near: Relaxation(problem, problem.n, joint=joint, upper_bound_J=j_ub,
                                        near=near),
                _first_point(problem, solver), solver,
            )  # fmt: skip
        except SolverError as exc:
            if not joint:
                raise
            # the relaxation alone solved in the first pass: a weaker bound, still certified
            warnings.warn(f"convex: the program with the joint envelope failed ({exc}); the "
                          "bound is the relaxation's alone", RuntimeWarning, stacklevel=2)  # fmt: skip
            problem.cache[key] = lower_bound(problem, solver, joint=False)
            problem.cache[("convex_bound_status", solver, True)] = (
                "fallback (the relaxation alone): "
                + problem.cache[("convex_bound_status", solver, False)])  # fmt: skip
            return problem.cache[key]
        problem.cache[key] = _bound(relax)
        problem.cache[("convex_bound_status", solver, bool(joint))] = relax.cp_problem.status
        _remember_dual(problem, relax)
        _remember_joint_plan(problem, relax, solver)
    return problem.cache[key]


def _remember_joint_plan(problem, relax, solver: str) -> None:
    """Keep the SC energy [J] of the joint program's solution (the default bound's program,
    the plan of ``convex``): joint_plan's reference; and its SC energy balance's multipliers
    (J/J), the grid bound's potential (joint_dual). The same program whoever solves it."""
    if relax.joint:
        problem.cache[("convex_joint_energy", solver)] = relax.e.value * E0
        dual = relax.balance.dual_value
        if dual is not None and np.all(np.isfinite(dual)):
            problem.cache[("convex_joint_dual", solver)] = np.asarray(dual, dtype=float).copy()


def joint_plan(problem, solver: str = "CLARABEL"):
    """The Result of the default bound's program's plan (its SC energy tracked, as ``convex``'s
    plan) in the plant, solving that program here unless a call already did for this problem
    (cached); None where it failed (lower_bound's fallback to the relaxation alone). ecms's
    costate "tracking" follows it: on the family's seeds 170 and 174 ecms came from 1.31 and
    1.06 % above the bound to 0.68 and 0.25 % with it instead of the relaxation alone's plan."""
    key = ("convex_joint_plan", solver)
    if key not in problem.cache:
        from ...simulate import simulate

        lower_bound(problem, solver)
        energy = problem.cache.get(("convex_joint_energy", solver))
        plan = None
        if energy is not None:
            plan = simulate(problem, _energy_plan(problem, energy), method="convex")
        problem.cache[key] = plan
    return problem.cache[key]


def bound_status(problem, solver: str = "CLARABEL", joint: bool = True) -> str | None:
    """The solver's status of the program whose optimum gave ``lower_bound`` ("optimal",
    "optimal_inaccurate", or "fallback ..." where the joint program failed); None before the
    bound was computed for this problem."""
    return problem.cache.get(("convex_bound_status", solver, bool(joint)))


def plan_upper_bound(problem, solver: str = "CLARABEL") -> float:
    """The simulated objective [J] of the plan of the relaxation without the joint envelope:
    a feasible plant trajectory, so the optimum is no larger (np.inf when the plan is not
    feasible). soc_band restricts the joint envelope to trajectories no worse than it."""
    res = relaxation_plan(problem, solver)
    return res.objective_J if res.feasible else np.inf


def relaxation_plan(problem, solver: str = "CLARABEL"):
    """The Result of the relaxation alone's plan (its SC energy tracked) in the plant: the
    first pass of the default bound, and the nominal SoC dp falls back to. Cached per problem;
    also caches that relaxation's bound and dual. Raises InfeasibleProblemError where the
    relaxation proves the problem infeasible."""
    key = ("convex_relaxation_plan", solver)
    if key not in problem.cache:
        from ...simulate import simulate

        relax = Relaxation(problem, problem.n, joint=False)
        relax.solve(solver)
        problem.cache[("convex_relaxation_point", solver)] = relax.operating_point()
        problem.cache.setdefault(("convex_lower_bound", solver, False), _bound(relax))
        problem.cache.setdefault(("convex_bound_status", solver, False), relax.cp_problem.status)
        _remember_dual(problem, relax)
        problem.cache[key] = simulate(problem, _tracking_plan(problem, relax), method="convex")
        del relax
        _return_freed_memory()
    return problem.cache[key]


def _return_freed_memory() -> None:
    """Give the memory the C and Rust parts of a solve have freed back to the system (glibc's
    malloc_trim; nothing elsewhere). The default bound solves the relaxation alone and then the
    joint program: on bus-long the first leaves 0.36 GiB freed but held, and in 2 of 7 fresh
    runs the second did not reuse it, a peak of 1.07 GiB instead of 0.88 (BENCHMARKS.md,
    2026-12-25)."""
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):  # not glibc (musl has no malloc_trim)
        return
    trim.argtypes = [ctypes.c_size_t]
    trim(0)


def joint_dual(problem, solver: str = "CLARABEL") -> np.ndarray | None:
    """The multipliers (J/J, one per stage) of the SC energy balance in the default bound's
    program, solving it here unless a call already did (cached with the bound); None where it
    failed or gave no finite multipliers. grid_lower_bound's potential: the marginal value of
    SC energy along the route."""
    lower_bound(problem, solver)
    return problem.cache.get(("convex_joint_dual", solver))


def _first_point(problem, solver: str = "CLARABEL"):
    """[the relaxation alone's operating point] where relaxation_plan has solved it for this
    problem (the joint program's lines near it: solve_joint), else None."""
    point = problem.cache.get(("convex_relaxation_point", solver))
    return None if point is None else [point]


def _tracking_plan(problem, relax):
    return _energy_plan(problem, relax.e.value * E0)


def _energy_plan(problem, energy):
    """The plan that tracks the SC energies ``energy`` [J] (E_0 .. E_n) in the plant."""
    return EnergyTrackingPolicy(
        energy, problem.e_sc_terminal_min + 1e-9 * problem.supercapacitor.energy_max_j
    )


def _remember_dual(problem, relax) -> None:
    """Keep the mean |multiplier| of the SC energy balance (J/J) of the relaxation ALONE
    (the same value whichever call solved it first; ecms's first guess, sc_dual)."""
    dual = relax.balance.dual_value
    if not relax.joint and dual is not None and np.all(np.isfinite(dual)):
        problem.cache["convex_sc_dual"] = float(np.mean(np.abs(dual)))
        problem.cache["convex_sc_dual_stages"] = np.abs(np.asarray(dual, dtype=float))


def sc_dual(problem, solver: str = "CLARABEL") -> float | None:
    """The relaxation alone's mean |multiplier| of the SC energy balance (J/J), solved here
    if no call has solved it for this problem yet (None where the solver gives no finite
    dual). A function of the problem only: a caller's result never depends on call order."""
    if "convex_sc_dual" not in problem.cache:
        relaxation_plan(problem, solver)  # solves the relaxation alone once and keeps its dual
        problem.cache.setdefault("convex_sc_dual", None)
    return problem.cache["convex_sc_dual"]


def sc_dual_profile(problem, solver: str = "CLARABEL") -> np.ndarray | None:
    """The relaxation alone's |multiplier| of the SC energy balance per stage (J/J), divided by
    its mean: the shape of the value of SC energy along the route, with the jumps where the
    SC's window or the terminal condition binds (ecms's costate="relaxation"). None where
    the solver gives no finite dual or a degenerate one (all zero). Same caching as sc_dual."""
    mean = sc_dual(problem, solver)
    dual = problem.cache.get("convex_sc_dual_stages")
    if mean is None or dual is None or not mean > 0:
        return None
    # a stage whose multiplier is (numerically) zero keeps a small positive factor, so that the
    # Hamiltonian still prices SC energy there
    return np.maximum(dual, 1e-6 * mean) / mean


def _bound(relax) -> float:
    """The solver's primal optimum less its gap tolerance: 1e-8 relative (Clarabel's full
    accuracy), 1e-4 relative when it reports only reduced accuracy (optimal_inaccurate) or
    when another solver, whose tolerances may be looser, solved it."""
    value = float(relax.cp_problem.value) * E0
    full = relax.cp_problem.status == "optimal" and getattr(relax, "solver_name", "") == "CLARABEL"
    tol = GAP_RTOL if full else INACCURATE_RTOL
    return value - tol * abs(value) - tol * E0
