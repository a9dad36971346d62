"""``mpc``: receding-horizon convex MPC (``formulations/mpc.md``).

At every stage the controller solves a program over the next ``horizon`` stages from the
measured SC energy, to the problem's terminal condition at the horizon's end, and runs the first
stage of its SC energy plan in the plant (the exact inverse of converter and ESR from the
measured energy, then the stage's battery and SC limits, as the convex plan does). The program
is compiled once with cvxpy Parameters (DPP) and re-solved every stage; beyond the route's end
the horizon is padded with stages of zero demand and a microsecond's duration.

Two variants:

* ``variant="cone"``: the relaxation of ``convex`` (emsopt/methods/convex/relaxation.py) over the horizon,
  with the battery's R / Voc^2 at the measured SoC, solved by Clarabel;
* ``variant="qp"``: a QP approximation for OSQP: SC energy linear in the converter's bus power
  (a charge and a discharge efficiency of the converter map at a quarter of its rating),
  battery chemical power P_B + kappa P_B^2, the SC's ESR loss as R_sc P^2 / V_mid^2. It is an
  approximation, not a relaxation: it gives no bound.

Both carry the battery's weighted wear where the problem's ``wear_weight_j_per_pct`` is > 0, as
the relaxation does (lines under the convex envelope of the wear rate, in the chemical power
for ``cone``, in the terminal power for ``qp``; formulations/ageing.md section 4).

The prediction is the route's demand by default; ``prediction="noise"`` multiplies the demand of
every future stage by 1 + e, e ~ N(0, prediction_error) drawn once per route (seed), and
``prediction="scale"`` scales the traction part P_D - P_aux by 1 + prediction_error; the plant
always runs the true demand, and the present stage's demand is known.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from .._validate import fraction, integer
from ..errors import InfeasibleProblemError, InvalidParameterError, SolverError
from ..policy import Policy
from ..progress import Progress, resolve
from . import register
from ._heuristic import internal_power_request
from .compiled import CompiledProgram, NotCompilable
from .convex import E0, P0, Relaxation, battery_kappa
from .convex.relaxation import wear_power

VARIANTS = {"cone": "CLARABEL", "qp": "OSQP"}
# the solvers' settings, the same through cvxpy and the direct engine
SETTINGS = {
    "OSQP": {"warm_start": True, "eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 20000,
             "polishing": False},
    # without iterative refinement (about a third less solver time a step), solved again with
    # the defaults (RETRY) where that ends short of "optimal": Clarabel's termination tests
    # the iterates themselves, so "optimal" means the same tolerances either way (the closed
    # loop moves by 1e-8 relative on bus-vecto-urban: BENCHMARKS.md, MPC, 2026-12-22)
    "CLARABEL": {"iterative_refinement_enable": False},
}  # fmt: skip
RETRY = {"OSQP": None, "CLARABEL": {}}
ENGINES = ("direct", "cvxpy")
PAD_DT_S = 1e-6  # duration of the stages that pad a horizon beyond the route's end [s]
PREDICTIONS = ("exact", "noise", "scale")


class QPApproximation:
    """The QP approximation over n stages (see the module doc), with the same Parameters
    interface as the parametric Relaxation (set_data, solve, e)."""

    def __init__(self, problem, n: int):
        import cvxpy as cp

        self.problem, self.n = problem, n
        sc, bat = problem.supercapacitor, problem.battery
        conv = problem.powertrain.converter
        quarter = 0.25 * conv.rated_power_w
        eta = float(conv.eta(quarter))
        self.kappa, voc_max = battery_kappa(bat, bat.soc_min, bat.soc_max)
        v_mid = float(sc.voltage(0.5 * (sc.energy_min_j + sc.energy_upper_j)))
        beta = sc.esr_ohm / v_mid**2 * P0  # SC ESR loss, scaled
        self.P_D = cp.Parameter(n, name="P_D")
        self.cap = cp.Parameter(n, name="brake_cap", nonneg=True)
        self.h = cp.Parameter(n, name="dt_scaled", nonneg=True)
        self.e_init = cp.Parameter(name="e0", nonneg=True)
        self.e_term = cp.Parameter(name="e_term", nonneg=True)
        self.dis = cp.Variable(n, name="P_cv_dis", nonneg=True)
        self.chg = cp.Variable(n, name="P_cv_chg", nonneg=True)
        self.brake = cp.Variable(n, name="P_brake", nonneg=True)
        self.e = cp.Variable(n + 1, name="E_sc")
        p_cv = self.dis - self.chg
        p_b = cp.Variable(n, name="P_B")  # a variable: no Parameter times a Parameter (DPP)
        rated = conv.rated_power_w / P0
        cons = [
            p_b == self.P_D - p_cv + self.brake,
            self.e[1:] == self.e[:-1] - cp.multiply(self.h, self.dis / eta - eta * self.chg),
            self.e[0] == self.e_init,
            self.e[1:] >= sc.energy_min_j / E0,
            self.e[1:n] <= sc.energy_upper_j / E0,
            self.e[n] >= self.e_term,
            self.dis <= rated,
            self.chg <= rated,
            self.brake <= self.cap,
            p_b <= voc_max * bat.max_discharge_current_a / P0,
            p_b >= -voc_max * bat.max_charge_current_a / P0,
        ]
        # the quadratic terms carry dt through sqrt(dt)-weighted copies, so that the QP's
        # matrix P holds no Parameter and OSQP can be updated in place between stages
        self.sqrt_h = cp.Parameter(n, name="sqrt_dt_scaled", nonneg=True)
        yb, yd, yc = (cp.Variable(n, name=f"y_{s}") for s in ("b", "dis", "chg"))
        cons += [
            yb == cp.multiply(self.sqrt_h, p_b),
            yd == cp.multiply(self.sqrt_h, self.dis),
            yc == cp.multiply(self.sqrt_h, self.chg),
        ]
        kp = self.kappa * P0
        obj = self.h @ p_b + kp * cp.sum_squares(yb) + beta * (cp.sum_squares(yd)
                                                               + cp.sum_squares(yc))  # fmt: skip
        # the weighted battery wear, as the relaxation takes it, in the terminal power
        wear = wear_power(problem, p_b, voc_max, cons)
        if wear is not None:
            obj = obj + self.h @ wear
        self.cp_problem = cp.Problem(cp.Minimize(obj), cons)

    def data_values(self, p_d, brake_cap, dt, e0, e_term, kappa) -> dict:
        """The parameters' values (as Relaxation.data_values; kappa is not the QP's).

        Parameters
        ----------
        p_d, brake_cap, dt, e0, e_term, kappa
            As Relaxation.data_values.

        Returns
        -------
        dict
            cvxpy Parameter -> value.
        """
        h = np.asarray(dt, dtype=float) * P0 / E0
        return {
            self.P_D: np.asarray(p_d, dtype=float) / P0,
            self.cap: np.asarray(brake_cap, dtype=float) / P0,
            self.h: h,
            self.sqrt_h: np.sqrt(h),
            self.e_init: max(e0 / E0, 0.0),
            self.e_term: max(e_term / E0, 0.0),
        }

    def set_data(self, p_d, brake_cap, dt, e0, e_term, kappa):
        """Set the parameters' values (arguments as ``data_values``)."""
        for param, val in self.data_values(p_d, brake_cap, dt, e0, e_term, kappa).items():
            param.value = val


def blocking(horizon: int, m: int) -> np.ndarray:
    """Start index (within the horizon) of each of the program's m stages: the first half
    of them are single stages, the rest split the remaining horizon into blocks of (nearly)
    equal numbers of stages (move blocking). No blocking when m == horizon."""
    if m >= horizon:
        return np.arange(horizon)
    fine = m // 2
    rest = np.linspace(fine, horizon, m - fine + 1).round().astype(int)[:-1]
    return np.concatenate((np.arange(fine), rest))


def aggregate(starts, p_d, cap, dt):
    """A block's demand and brake capacity as its time-weighted means, its duration the sum."""
    dt_b = np.add.reduceat(dt, starts)
    return (np.add.reduceat(p_d * dt, starts) / dt_b, np.add.reduceat(cap * dt, starts) / dt_b,
            dt_b)  # fmt: skip


class MPCPolicy(Policy):
    """Receding-horizon convex MPC (see the module doc)."""

    def __init__(self, horizon, variant, prediction, prediction_error, seed, program_stages,
                 progress=False, engine="direct"):  # fmt: skip
        super().__init__()
        self.horizon, self.variant, self.progress = horizon, variant, progress
        self.engine = engine
        self.m = min(horizon, program_stages)  # stages of the program
        self.prediction, self.prediction_error, self.seed = prediction, prediction_error, seed

    def reset(self, problem) -> None:
        st = problem.stages
        p = self.horizon
        self.problem = problem
        self.bar = Progress(st.n, f"mpc p={p}", self.progress)
        pred = st.P_D.copy()
        if self.prediction == "noise":
            rng = np.random.default_rng(self.seed)
            pred = pred * (1.0 + self.prediction_error * rng.standard_normal(st.n))
        elif self.prediction == "scale":
            pred = st.P_aux + (1.0 + self.prediction_error) * (st.P_D - st.P_aux)
        pad = np.zeros(p)
        self.pred = np.concatenate((pred, pad))
        self.cap = np.concatenate((st.brake_cap, pad))
        # beyond the route: stages of (almost) zero duration; not exactly zero, so that the
        # program's sparsity pattern never changes and OSQP can be updated in place
        self.dt = np.concatenate((st.dt, np.full(p, PAD_DT_S)))
        # the terminal condition itself (the bound's tolerance would land on the plant's edge)
        self.e_term = problem.e_sc_terminal_min + 1e-9 * problem.supercapacitor.energy_max_j
        t0 = time.perf_counter()
        self.groups = blocking(p, self.m)
        if self.variant == "cone":
            self.prog = Relaxation(problem, self.m, parametric=True)
        else:
            self.prog = QPApproximation(problem, self.m)
        self.solver = VARIANTS[self.variant]
        self.compiled = None
        if self.engine == "direct":
            # the program's data read off cvxpy once; each step updates the solver in place
            self.prog.set_data(*self._data(0, problem.e_sc_initial, problem.soc_batt_initial))
            try:
                self.compiled = CompiledProgram(self.prog.cp_problem, self.solver,
                                                SETTINGS[self.solver], reuse=True,
                                                retry=RETRY[self.solver])  # fmt: skip
            except NotCompilable as exc:
                warnings.warn(f"mpc: engine='direct' is not available here ({exc}); every "
                              "step goes through cvxpy", RuntimeWarning, stacklevel=2)  # fmt: skip
        self.build_s = time.perf_counter() - t0
        self.step_s, self.solver_s, self.overhead_s, self.relaxed = [], [], [], 0
        self.inaccurate = []  # stages whose program the solver solved to reduced accuracy
        self.retries = 0  # solves again with RETRY's settings (engine cvxpy; direct: its own)
        self.plant = problem.plant
        self.info = {"horizon": p, "program_stages": self.m, "variant": self.variant,
                     "solver": self.solver, "prediction": self.prediction,
                     "engine": "direct" if self.compiled is not None else "cvxpy"}  # fmt: skip

    @property
    def info(self) -> dict:
        """What the run reports (Policy.info): the step's medians and counts computed when it
        is read, not at every step (over all the steps so far, that was quadratic in the
        route)."""
        if getattr(self, "_stale", False):
            self._report()
        return self._info

    @info.setter
    def info(self, value: dict) -> None:
        self._info = value

    def _data(self, k, e_sc, soc_batt):
        """The program's data at stage k from the measured state: the horizon's predicted
        demand (the present stage's measured), brake capacity and durations, aggregated into
        the program's blocks; the SC energy, the terminal target, kappa at the battery SoC."""
        sl = slice(k, k + self.horizon)
        pred = self.pred[sl].copy()
        pred[0] = self.problem.stages.P_D[k]  # the present demand is measured
        bat = self.problem.battery
        kappa = float(bat.resistance(soc_batt) / bat.ocv(soc_batt) ** 2)
        p_d, cap, dt = aggregate(self.groups, pred, self.cap[sl], self.dt[sl])
        return p_d, cap, dt, e_sc, self.e_term, kappa

    def _solve(self, values):
        """Solve the horizon's program at ``values`` (Parameter -> value: the direct engine
        takes them as they are, cvxpy from the Parameters, which decide set)."""
        import cvxpy as cp

        t0 = time.perf_counter()
        if self.compiled is not None:
            status = self.compiled.solve(values)
            if status == "solver_error":  # as cvxpy raises it: not the horizon's infeasibility
                raise SolverError(f"mpc: solver {self.solver} failed (status "
                                  f"{self.compiled.last_status!s})")  # fmt: skip
            self.step_s.append(time.perf_counter() - t0)
            self.solver_s.append(self.compiled.solver_s)
            self.overhead_s.append(self.step_s[-1] - self.compiled.solver_s)
            return status
        try:
            # cvxpy's per-solve "Solution may be inaccurate" warning is replaced by the count
            # in the result's info and one warning at the route's end (decide)
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                retry = RETRY[self.solver]
                failed = False
                try:
                    self.prog.cp_problem.solve(solver=self.solver, **SETTINGS[self.solver])
                except cp.error.SolverError:
                    if retry is None:
                        raise
                    failed = True  # the retry decides
                if retry is not None and (failed or self.prog.cp_problem.status != "optimal"):
                    self.retries += 1
                    # a new solver: cvxpy's cached one would keep the first try's settings
                    self.prog.cp_problem.solve(solver=self.solver, warm_start=False, **retry)
        except cp.error.SolverError as exc:
            raise SolverError(f"mpc: solver {self.solver} failed: {exc}") from None
        self.step_s.append(time.perf_counter() - t0)
        self.solver_s.append(self.prog.cp_problem.solver_stats.solve_time or 0.0)
        # cvxpy's own part: applying the Parameters to the compiled program
        self.overhead_s.append(self.prog.cp_problem.compilation_time or 0.0)
        return self.prog.cp_problem.status

    def _e_next(self) -> float:
        """The planned SC energy at the end of the present stage [J]."""
        if self.compiled is not None:
            return float(self.compiled.value(self.prog.e)[1]) * E0
        return float(self.prog.e.value[1]) * E0

    def _report(self):
        # step: one solve (the data's update included); solver: the solver's solve call
        # (engine cvxpy: the time the solver reports); overhead: the direct engine's data
        # product and the solver's update, or cvxpy's compilation_time
        self._stale = False
        self._info.update(
            relaxed_horizons=self.relaxed, build_s=self.build_s, solves=len(self.step_s),
            step_median_s=float(np.median(self.step_s)),
            solver_median_s=float(np.median(self.solver_s)),
            overhead_median_s=float(np.median(self.overhead_s)),
            inaccurate_solves=len(self.inaccurate),
            retried_solves=self.compiled.retries if self.compiled is not None else self.retries,
            first_inaccurate_stage=self.inaccurate[0] if self.inaccurate else None,
        )  # fmt: skip

    def decide(self, k, state) -> float:
        st = self.problem.stages
        self.bar.update(k + 1)
        values = self.prog.data_values(*self._data(k, state.e_sc, state.soc_batt))
        if self.compiled is None:
            for param, val in values.items():
                param.value = val
        status = self._solve(values)
        if status not in ("optimal", "optimal_inaccurate"):
            # the terminal target cannot be reached within the horizon: drop it for this stage
            self.relaxed += 1
            values[self.prog.e_term] = 0.0
            self.prog.e_term.value = 0.0
            status = self._solve(values)
            if status not in ("optimal", "optimal_inaccurate"):
                self.bar.close()
                raise InfeasibleProblemError(
                    f"mpc: at stage {k} the horizon's program is {status} even without its "
                    f"terminal target (solver {self.solver}); the stage cannot be served"
                )
        if status == "optimal_inaccurate":
            self.inaccurate.append(k)
        e_next = self._e_next()
        if k == st.n - 1:  # the last stage: the terminal condition, not the solver's tolerance
            e_next = max(e_next, self.e_term)
        self._stale = True  # the step's figures: computed when info is read (_report)
        if k == st.n - 1 and self.inaccurate:
            warnings.warn(
                f"mpc: the solver ({self.solver}) solved {len(self.inaccurate)} of "
                f"{len(self.step_s)} horizon programs to reduced accuracy only "
                f"(optimal_inaccurate), first at stage {self.inaccurate[0]}; every decision "
                "ran through the plant, so the trajectory is the plant's (result.info)",
                RuntimeWarning, stacklevel=2)  # fmt: skip
        return internal_power_request((state.e_sc - e_next) / st.dt[k], st.P_D[k],
                                      state.soc_batt, state.e_sc, st.dt[k], self.plant)  # fmt: skip


def build(problem, *, horizon, variant, prediction, prediction_error, seed,
          program_stages, progress, engine) -> MPCPolicy:  # fmt: skip
    if variant not in VARIANTS:
        raise InvalidParameterError(
            f"mpc: variant={variant!r}; valid: 'cone' (the relaxation, Clarabel) or 'qp' "
            "(a QP approximation, OSQP)"
        )
    if prediction not in PREDICTIONS:
        raise InvalidParameterError(
            f"mpc: prediction={prediction!r}; valid: {', '.join(PREDICTIONS)}"
        )
    if engine not in ENGINES:
        raise InvalidParameterError(
            f"mpc: engine={engine!r}; valid: 'direct' (the solver's data updated in place) or "
            "'cvxpy' (every step through cvxpy)"
        )
    from ..limits import MAX_STAGES

    try:
        progress = resolve(progress)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"mpc: {exc}") from None

    return MPCPolicy(
        integer("mpc: horizon", horizon, minimum=1, maximum=MAX_STAGES), variant, prediction,
        fraction("mpc: prediction_error", prediction_error, low=-0.9, high=1.0),
        integer("mpc: seed", seed, minimum=0),
        integer("mpc: program_stages", program_stages, minimum=2), progress, engine,
    )  # fmt: skip


register(
    "mpc",
    build,
    knows="lookahead",
    description="receding-horizon convex MPC (cvxpy DPP, compiled once): the relaxation "
    "(Clarabel) or a QP approximation (OSQP) over the next `horizon` stages",
    options={
        "horizon": (100, "look-ahead in stages"),
        "variant": (
            "cone",
            "'cone': the convex relaxation (Clarabel); 'qp': a QP approximation (OSQP), no bound",
        ),
        "prediction": (
            "exact",
            "'exact': the route's demand; 'noise': relative Gaussian "
            "noise on future stages; 'scale': traction demand scaled",
        ),
        "prediction_error": (0.1, "noise standard deviation, or the scale's deviation from 1"),
        "seed": (0, "random seed of the noise"),
        "program_stages": (
            20,
            "stages of the program: a longer horizon keeps the first half "
            "of them single and blocks the rest (move blocking)",
        ),
        "progress": (
            "auto",
            "the stages on stderr: 'auto' where stderr is a terminal, true, false",
        ),
        "engine": (
            "direct",
            "'direct': the program's solver data read off cvxpy once and updated in place "
            "each step (emsopt/methods/compiled.py); 'cvxpy': every step through cvxpy (the "
            "reference; same decisions)",
        ),
    },  # fmt: skip
    formulation="mpc.md",
)
