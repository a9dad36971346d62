"""``nlp``: the full-horizon direct NLP of the exact plant in CasADi + IPOPT
(``formulations/nlp.md``).

Decision variables per stage k: SC energy E_{k+1} and battery SoC s_{k+1} (states), SC current
I_sc,k, battery current I_B,k, converter bus-side power P_cv,k and friction brake power
P_brake,k. Equality constraints per stage are the plant of architecture.md section 4 written with the
currents as variables (so the square roots of the plant's current formulas become quadratic
equalities and the root's branch an inequality):

    E_{k+1} = E_k - V_k I_sc,k dt_k,              V_k = sqrt(2 E_k / C)
    s_{k+1} = s_k - I_B,k dt_k / Q
    V_k I_sc,k - R_sc I_sc,k^2 = P_sc(P_cv,k)       (converter map)
    Voc(s_k) I_B,k - R(s_k) I_B,k^2 = P_D,k - P_cv,k + P_brake,k
    V_k - 2 R_sc I_sc,k >= 0,  Voc(s_k) - 2 R(s_k) I_B,k >= 0   (the physical root)

with the windows, current limits, converter rating and brake capacity as bounds and the terminal
SC condition as a bound on E_N. Objective: sum (Voc I_B + c_I I_B^2) dt, plus the weighted
battery wear where the problem's wear weight is > 0 (ageing.wear_cost_sym, abs(I_B) rounded). IPOPT needs second
derivatives, so the converter map's kinks (at 0 W and at its breakpoints) and the SoC tables'
kinks are rounded over a small width (``smoothing``); the plan found is then run in the exact
plant by tracking its SC energy, and the plant's objective is the one reported.

IPOPT starts from a plant trajectory (``warm_start``): a feasible point of the NLP up to the
rounding. The program is not convex (the converter's efficiency rises steeply at light load,
so its loss is concave there), so IPOPT finds a local optimum near its start: from the DP's
trajectory (the default) it converges in a few dozen iterations and removes the DP's grid and
nominal-SoC errors; from the convex plan, whose relaxed converter operates inside the hull of
the light-load region, it needs hundreds of iterations on bus-vecto-urban and ends in a worse
local optimum (numbers in formulations/nlp.md).
The plan IPOPT finds is judged in the plant against its start, and where it is worse there
(the rounded program's optimum need not be the plant's) the start's own trajectory is kept
(``info['kept_warm_start']``): nlp is never worse than its warm start.

IPOPT also stops where its objective has stalled (``stall_tol``), and on long routes the
stage's functions are compiled to C (``jit``); both in formulations/nlp.md.
"""

from __future__ import annotations

import shutil
import time

import numba
import numpy as np

from .._validate import integer, positive
from ..ageing import wear_cost_sym
from ..errors import InvalidParameterError, SolverError
from ..physics import converter_sc_power_split_sym, interp_sym, sc_voltage, terminal_power
from ..progress import Progress, resolve
from . import register
from .convex import EnergyTrackingPolicy

WARM_STARTS = ("dp", "convex")
ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# jit="auto" compiles the stage's functions where the route has at least this many stages (the
# compiler's 1.5 to 2 s pay back from about 5,000 stages, formulations/nlp.md section 2)
JIT_STAGES = 5000
C_COMPILERS = ("gcc", "cc", "clang")
# where IPOPT also stops (stall_tol > 0): iterates feasible to STALL_FEASIBILITY and
# complementary to STALL_COMPLEMENTARITY (the scaled program's largest bound slack x multiplier)
STALL_FEASIBILITY = 1e-5
STALL_COMPLEMENTARITY = 1e-2


def c_compiler() -> str | None:
    """The first C compiler on the PATH that CasADi's 'shell' JIT can call, or None."""
    for name in C_COMPILERS:
        if shutil.which(name):
            return name
    return None


def _warm_start(problem, method):
    from ..solve import solve  # late: solve imports the registry

    res = solve(problem, method)
    if not res.feasible:
        raise SolverError(
            f"nlp: the warm start '{method}' is not a feasible plant trajectory ({res.status}); "
            f"choose another warm_start ({', '.join(WARM_STARTS)})"
        )
    return res


ROWS = ("I_sc", "I_B", "P_dis", "P_chg", "E", "soc")  # variables of a stage (E, soc: at its end)


class Program:
    """The NLP over all stages as a CasADi problem: one stage's constraints and cost as a
    scalar CasADi Function, mapped over the stages (so the derivatives are built once per
    stage, not over the whole route), solved by IPOPT."""

    def __init__(self, problem, smoothing: float, compiler: str | None = None):
        import casadi as ca

        self.problem = problem
        st = problem.stages
        n = st.n
        bat, sc = problem.battery, problem.supercapacitor
        conv = problem.powertrain.converter
        p_bp, eta, rated = conv.kernel_args()
        self.n = n
        # scales: every variable and constraint near 1
        self.scale = {
            "I_sc": sc.max_current_a,
            "I_B": bat.max_discharge_current_a,
            "P_dis": max(rated, float(np.max(np.abs(st.P_D)))),
            "E": sc.energy_max_j,
            "soc": 1.0,
        }
        self.scale["P_chg"] = self.scale["P_dis"]
        s_p, s_e = self.scale["P_dis"], self.scale["E"]
        s_isc, s_ib = self.scale["I_sc"], self.scale["I_B"]
        # objective: per stage of the route on average, so that its gradient is near 1 (as the
        # bound multipliers IPOPT starts from)
        self.s_obj = float(np.sum(np.abs(st.P_D) * st.dt)) / n or 1.0
        self.w_conv = smoothing * float(np.min(np.diff(p_bp)))
        self.w_soc = smoothing * float(np.min(np.diff(bat.soc_breakpoints)))
        # --- one stage ------------------------------------------------------------------------
        z = ca.SX.sym("z", 2)  # (E, soc) at the stage start, scaled
        w = ca.SX.sym("w", len(ROWS))  # this stage's variables, scaled
        prm = ca.SX.sym("p", 2)  # (P_D [W], dt [s])
        e_k, s_k = z[0] * s_e, z[1]
        i_sc, i_b = w[0] * s_isc, w[1] * s_ib
        p_dis, p_chg = w[2] * s_p, w[3] * s_p
        e_next, s_next = w[4] * s_e, w[5]
        p_d, dt = prm[0], prm[1]
        v = sc_voltage(e_k, sc.capacitance_f)
        r_sc = sc.esr_ohm
        voc = interp_sym(s_k, bat.soc_breakpoints, bat.ocv_table_v, self.w_soc)
        rb = interp_sym(s_k, bat.soc_breakpoints, bat.resistance_table_ohm, self.w_soc)
        # the converter with its discharge and charge parts apart (P_cv = P_dis - P_chg, both
        # >= 0): no branch at P_cv = 0, where the map has its corner; using both at once only
        # adds loss, so the optimum does not
        p_sc = converter_sc_power_split_sym(p_dis, p_chg, p_bp, eta, self.w_conv)
        g = ca.vertcat(
            (e_next - e_k + v * i_sc * dt) / s_e,
            s_next - s_k + i_b * dt / bat.capacity_as,
            (v * i_sc - r_sc * i_sc * i_sc - p_sc) / s_p,
            # battery terminal power = demand - converter + brake, 0 <= brake <= capacity
            (voc * i_b - rb * i_b * i_b - (p_d - p_dis + p_chg)) / s_p,
            (v - 2.0 * r_sc * i_sc) / (2.0 * r_sc * s_isc),
            (voc - 2.0 * rb * i_b) / (2.0 * float(bat.resistance_table_ohm.min()) * s_ib),
        )
        cost = voc * i_b + problem.current_weight * i_b * i_b
        cost = (cost * dt + wear_cost_sym(i_b, dt, problem, smoothing)) / self.s_obj
        # compiled to C where a compiler is given (CasADi's JIT; the derivatives CasADi makes
        # of the stage inherit it): the same operations, about 4 times faster than CasADi's
        # virtual machine on its 550 instructions and its Hessian's 1,700
        self.compiler = compiler
        jit = {}
        if compiler is not None:
            jit = {
                "jit": True,
                "compiler": "shell",
                "jit_cleanup": True,
                "jit_options": {"compiler": compiler, "flags": ["-O1"], "verbose": False},
            }
        stage = ca.Function("stage", [z, w, prm], [g, cost], jit)
        # --- all stages -------------------------------------------------------------------------
        W = ca.MX.sym("W", len(ROWS), n)
        z0 = ca.DM([problem.e_sc_initial / s_e, problem.soc_batt_initial])
        Z = ca.horzcat(z0, W[4:6, : n - 1]) if n > 1 else z0
        # the stages evaluated on as many threads as numba's kernels take (NUMBA_NUM_THREADS;
        # one per worker under pytest-xdist and Dask): the same values, IPOPT's same iterates
        # (bus-vecto-urban: 8.5 -> 7.4 s of IPOPT on 2 threads, BENCHMARKS.md)
        threads = max(1, min(int(numba.get_num_threads()), n))
        mapped = stage.map(n, "thread", threads) if threads > 1 else stage.map(n)
        G, C = mapped(Z, W, ca.DM(np.vstack([st.P_D, st.dt])))
        self.solver_inputs = {"x": ca.vec(W), "f": ca.sum2(C), "g": ca.vec(G)}
        # --- bounds (column-major: stage by stage) -------------------------------------------
        e_term = problem.e_sc_terminal_min - 1e-9 * sc.energy_max_j
        e_lo = np.full(n, sc.energy_min_j)
        e_lo[-1] = max(e_lo[-1], min(e_term, sc.energy_upper_j))
        lb = np.vstack([
            np.full(n, -1.0),
            np.full(n, -bat.max_charge_current_a / s_ib),
            np.zeros(n),
            np.zeros(n),
            e_lo / s_e,
            np.full(n, bat.soc_min),
        ])  # fmt: skip
        ub = np.vstack([
            np.full(n, 1.0),
            np.full(n, 1.0),
            np.full(n, rated / s_p),
            np.full(n, rated / s_p),
            np.full(n, sc.energy_upper_j / s_e),
            np.full(n, bat.soc_max),
        ])  # fmt: skip
        self.lbx, self.ubx = lb.T.ravel(), ub.T.ravel()
        zero = np.zeros(n)
        inf = np.full(n, np.inf)
        self.lbg = np.zeros(6 * n)
        self.ubg = np.vstack([zero, zero, zero, st.brake_cap / s_p, inf, inf]).T.ravel()

    def start_from(self, res) -> np.ndarray:
        """The scaled variable vector of a plant trajectory (a Result), clipped into bounds."""
        p_cv = res["P_cv"]
        cols = {
            "I_sc": res["I_sc"],
            "I_B": res["I_B"],
            "P_dis": np.maximum(p_cv, 0.0),
            "P_chg": np.maximum(-p_cv, 0.0),
            "E": res.e_sc[1:],
            "soc": res.soc[1:],
        }
        x0 = np.vstack([cols[r] / self.scale[r] for r in ROWS]).T.ravel()
        return np.clip(x0, self.lbx, self.ubx)

    def unpack(self, x) -> dict:
        w = np.asarray(x, dtype=float).reshape(self.n, len(ROWS))
        out = {r: w[:, i] * self.scale[r] for i, r in enumerate(ROWS)}
        return {
            "E": np.concatenate([[self.problem.e_sc_initial], out["E"]]),
            "soc": np.concatenate([[self.problem.soc_batt_initial], out["soc"]]),
            "I_sc": out["I_sc"],
            "I_B": out["I_B"],
            "P_cv": out["P_dis"] - out["P_chg"],
        }

    def solve(self, x0, settings: dict, bar=None):
        """IPOPT from x0 with ``settings``; (solution, stats, wall time [s]). ``bar``: a
        Progress counter redrawn at every IPOPT iteration (None: no callback)."""
        import casadi as ca

        opts = {"ipopt": dict(settings), "print_time": False}
        if bar is not None and bar.on:
            report = _iteration_report(self.lbx.size, self.lbg.size, bar, self.s_obj)
            opts["iteration_callback"] = report
        try:
            solver = ca.nlpsol("emsopt_nlp", "ipopt", self.solver_inputs, opts)
        except RuntimeError as exc:
            reason = str(exc).splitlines()[-1].split(": ", 1)[-1]
            if "option" in reason.lower():  # an option IPOPT does not know, or a bad value
                raise InvalidParameterError(f"nlp: IPOPT refused an option ({reason})") from None
            raise SolverError(f"nlp: IPOPT could not be set up ({reason})") from None
        t0 = time.perf_counter()
        try:
            sol = solver(x0=x0, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        except RuntimeError as exc:
            raise SolverError(f"nlp: IPOPT failed: {str(exc).splitlines()[-1]}") from None
        wall = time.perf_counter() - t0
        stats = solver.stats()
        return sol, stats, wall


def _iteration_report_class():
    """A CasADi callback that IPOPT calls after every iteration (CasADi's nlpsol option
    ``iteration_callback``): it redraws the progress line with the iteration count and the
    objective. Defined on first use, so that importing the method does not import CasADi."""
    import casadi as ca

    class IterationReport(ca.Callback):
        def __init__(self, nx, ng, bar, scale):
            ca.Callback.__init__(self)
            self.nx, self.ng, self.bar, self.scale, self.k = nx, ng, bar, scale, 0
            self.construct("emsopt_nlp_progress", {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name == "f":
                return ca.Sparsity.scalar()
            if name in ("x", "lam_x"):
                return ca.Sparsity.dense(self.nx)
            if name in ("g", "lam_g"):
                return ca.Sparsity.dense(self.ng)
            return ca.Sparsity(0, 0)

        def eval(self, arg):
            self.k += 1
            f = float(arg[ca.nlpsol_out().index("f")]) * self.scale
            self.bar.update(self.k, f"iterations, objective {f / 3.6e6:.6f} kWh")
            return [0]

    return IterationReport


def _iteration_report(nx, ng, bar, scale):
    return _iteration_report_class()(nx, ng, bar, scale)


def _program(problem, smoothing, jit):
    """The Program, compiled where ``jit`` says so: (program, what was done for info['jit'])."""
    if jit == "auto":
        jit = problem.stages.n >= JIT_STAGES
    if not jit:
        return Program(problem, smoothing), "off"
    compiler = c_compiler()
    if compiler is None:
        return Program(problem, smoothing), f"off (no C compiler found: {', '.join(C_COMPILERS)})"
    try:
        return Program(problem, smoothing, compiler), f"compiled ({compiler})"
    except RuntimeError as exc:  # the compiler failed: the same program, interpreted
        reason = str(exc).strip().splitlines()[-1][:200]
        return Program(problem, smoothing), f"off (compiling failed: {reason})"


def build(problem, *, warm_start, max_iter, tol, smoothing, stall_tol, jit, ipopt, progress):
    if warm_start not in WARM_STARTS:
        raise InvalidParameterError(
            f"nlp: warm_start={warm_start!r}; valid: {', '.join(WARM_STARTS)}"
        )
    max_iter = integer("nlp: max_iter", max_iter, minimum=1)
    tol = positive("nlp: tol", tol)
    smoothing = positive("nlp: smoothing", smoothing)
    stall_tol = positive("nlp: stall_tol", stall_tol, allow_zero=True, maximum=1.0)
    if not (jit == "auto" or isinstance(jit, bool)):
        raise InvalidParameterError(f"nlp: jit={jit!r}; valid: 'auto', True or False")
    if smoothing > 0.5:
        raise InvalidParameterError(f"nlp: smoothing={smoothing!r}; valid is 0 < smoothing <= 0.5")
    if not isinstance(ipopt, dict):
        raise InvalidParameterError(f"nlp: ipopt must be a dict of IPOPT options, got {ipopt!r}")
    try:
        progress = resolve(progress)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"nlp: {exc}") from None
    t0 = time.perf_counter()
    start = _warm_start(problem, warm_start)
    t_warm = time.perf_counter() - t0
    t1 = time.perf_counter()
    prog, jit_done = _program(problem, smoothing, jit)
    t_build = time.perf_counter() - t1
    x0 = prog.start_from(start)
    base = {
        "print_level": 0,
        "sb": "yes",
        "max_iter": max_iter,
        "tol": tol,
        "acceptable_tol": 1e3 * tol,
        # the start is a plant trajectory: move it only a little into the interior
        "bound_push": 1e-4,
        "bound_frac": 1e-4,
        "mu_init": 1e-4,
        "mu_strategy": "adaptive",
    }
    if stall_tol > 0:
        # IPOPT's "acceptable" stop used as a stall test: two iterations in a row feasible and
        # complementary (STALL_*) whose objective moved by less than stall_tol
        # (relative). Past that point IPOPT moves along the rounded program's flat directions
        # and the plan's plant objective changes by less than 1e-9 (formulations/nlp.md 3)
        base.update({
            "acceptable_tol": 1e10,
            "acceptable_iter": 2,
            "acceptable_constr_viol_tol": STALL_FEASIBILITY,
            "acceptable_compl_inf_tol": STALL_COMPLEMENTARITY,
            "acceptable_obj_change_tol": stall_tol,
        })  # fmt: skip
    attempts = [
        ("adaptive barrier", {**base, **ipopt}),
        ("monotone barrier", {**base, "mu_strategy": "monotone", **ipopt}),
    ]
    tried = []
    for label, settings in attempts:
        bar = Progress(None, f"nlp ({label})", progress)
        try:
            sol, stats, wall = prog.solve(x0, settings, bar)
        finally:
            bar.close()
        status = stats.get("return_status", "unknown")
        tried.append(f"{label}: {status} after {stats.get('iter_count', '?')} iterations")
        if status in ACCEPTED:
            break
    else:
        raise SolverError(
            f"nlp: IPOPT did not converge on '{problem.name}' ({'; '.join(tried)}); try "
            "another warm_start, a larger max_iter or a larger smoothing"
        )
    z = prog.unpack(sol["x"])
    predicted = float(sol["f"]) * prog.s_obj
    if not np.all(np.isfinite(z["E"])):
        raise SolverError(f"nlp: IPOPT returned non-finite values ({status})")
    e_final_min = problem.e_sc_terminal_min + 1e-9 * problem.supercapacitor.energy_max_j
    policy = EnergyTrackingPolicy(z["E"], e_final_min)
    # IPOPT's local optimum of the rounded program can be worse in the exact plant than the
    # plant trajectory it started from (the family's seed 188: 0.41 % above its dp start): the
    # better of the two is kept, judged in the plant
    from ..simulate import simulate

    run = simulate(problem, policy)
    kept_start = not run.feasible or run.objective_J > start.objective_J
    if kept_start:
        policy = EnergyTrackingPolicy(start.e_sc, e_final_min)
    policy.predicted_objective_J = predicted
    policy.info = {
        "ipopt_status": status,
        "iterations": int(stats.get("iter_count", -1)),
        "attempts": tried,
        "ipopt_s": wall,
        "build_s": t_build,
        "jit": jit_done,
        "warm_start": warm_start,
        "warm_start_s": t_warm,
        "warm_start_objective_J": start.objective_J,
        # the plan is the warm start's own trajectory: IPOPT's was worse in the plant
        "kept_warm_start": bool(kept_start),
        "ipopt_plan_objective_J": float(run.objective_J) if run.feasible else None,
        # a KKT point at the start itself (IPOPT moved nothing): say so rather than hide it
        "moved_from_warm_start": bool(np.max(np.abs(np.asarray(sol["x"]).ravel() - x0)) > 1e-6),
        "variables": int(prog.lbx.size),
        "constraints": int(prog.lbg.size),
        "P_cv_plan_W": z["P_cv"],
        "soc_plan": z["soc"],
        "battery_balance_residual_W": _residual(problem, z),
    }
    return policy


def _residual(problem, z) -> float:
    """Largest violation [W] of the battery's power balance (0 <= brake <= capacity) at the
    solution with the exact tables: what the SoC tables' rounding leaves."""
    bat = problem.battery
    st = problem.stages
    voc = bat.ocv(z["soc"][:-1])
    rb = bat.resistance(z["soc"][:-1])
    p_b = terminal_power(z["I_B"], voc, rb)
    brake = p_b - (st.P_D - z["P_cv"])
    return float(max(np.max(-brake), np.max(brake - st.brake_cap), 0.0))


register(
    "nlp",
    build,
    knows="route",
    description="full-horizon direct NLP of the exact plant (CasADi + IPOPT), warm-started "
    "from a plant trajectory (the DP's by default)",
    options={
        "warm_start": ("dp", "method whose plant run starts IPOPT: dp or convex"),
        "max_iter": (500, "IPOPT iterations at most per attempt"),
        "tol": (1e-9, "IPOPT's tolerance (the objective is scaled to the route's |P_D| dt)"),
        "stall_tol": (
            1e-9,
            "IPOPT also stops where two iterations in a row are feasible to "
            f"{STALL_FEASIBILITY:g} and complementary to {STALL_COMPLEMENTARITY:g} (scaled) and "
            "the objective moved by less than this, relative (IPOPT's acceptable_* options); "
            "0: only tol stops it",
        ),
        "jit": (
            "auto",
            "compile the stage's functions to C with CasADi's JIT (a C compiler on the PATH: "
            f"{', '.join(C_COMPILERS)}): 'auto' where the route has {JIT_STAGES} stages or "
            "more, True, False; without a compiler the program is interpreted",
        ),
        "smoothing": (
            0.1,
            "width over which the kinks of the converter's efficiency map and of the SoC tables "
            "are rounded, as a fraction of each table's shortest segment",
        ),
        "ipopt": ({}, "further IPOPT options, e.g. {'print_level': 5}"),
        "progress": (
            "auto",
            "IPOPT's iterations on stderr: 'auto' where stderr is a terminal, true, false",
        ),
    },
    formulation="nlp.md",
)
