"""``ecms``: PMP with the SC energy as the state, solved by shooting on the initial costate
(``formulations/ecms.md``).

Each stage minimises the Hamiltonian H = P_chem + c_I I_B^2 + s P_sc_int(P_cv, E) exactly on its
feasible interval (the minimiser of ``aecms``, emsopt/methods/aecms.py); s = -lambda is the
equivalence factor. With ``costate="dynamic"`` it follows PMP's costate equation,
ds/dt = s dP_sc_int/dE at the chosen request (E enters through the SC voltage); with
"constant" it stays s_0; with "relaxation" it is s_0 times the shape of the convex relaxation's
multipliers along the route; with "tracking" that, times exp(-gain (E - E_ref) / window), where
E_ref is the SC energy of the plan of the default bound's program (``convex``'s plan, the
relaxation alone's where that program failed; one run per gain); "auto" (default) shoots all
of them and keeps the least simulated objective. The initial factor s_0 is found by shooting: the final SC energy rises with s_0
(dearer SC energy, less of it used), so s_0 is bracketed and bisected to the smallest value
whose closed-loop run meets the terminal condition; a jump of the terminal map (a
discontinuity) only narrows the bracket. Then the meeting factors are scanned and searched for
the least simulated objective, and where the condition binds the bracket's two factors are
tried switched at one stage (the blend). The first guess is the convex relaxation's dual of
the SC energy balance, averaged over the route, where the relaxation solves.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._validate import integer
from ..ageing import wear_args
from ..errors import InvalidParameterError, SolverError
from ..physics import COL, NCOL, plant_step, sc_internal_power, sc_internal_power_de
from . import register
from .aecms import feasible_interval, minimise_hamiltonian
from .policies import KernelPolicy

SHORTFALL = COL["shortfall"]
MAX_FACTOR_RATIO = 1e6  # the bracket's largest factor, relative to the first guess
MAX_SHOTS = 1000  # closed-loop runs at most per phase of the shooting (an option's upper limit)
ARCS = ("reset", "none")


@njit(cache=True)
def _decide(k, soc, e, p_d, cap, dt, s_state, dynamic, reset, c_i, wear, plant, profile, e_ref,
            gain):  # fmt: skip
    c, r_sc = plant.capacitance_f, plant.esr_ohm
    e_min, e_max = plant.energy_min_j, plant.energy_upper_j
    p_bp, eta = plant.converter_power_w, plant.converter_efficiency
    a, b, voc, rb, pb_lo = feasible_interval(p_d[k], cap[k], soc, e, dt[k], plant)
    s = s_state[0] * profile[k]  # the stage's factor: the costate times the profile's shape
    if gain != 0.0:  # costate 'tracking': dearer SC energy below the reference, cheaper above
        s *= math.exp(-gain * (e - e_ref[k]) / (e_max - e_min))
    u = minimise_hamiltonian(a, b, s, p_d[k], cap[k], e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp,
                             eta)  # fmt: skip
    if dynamic:  # PMP's costate equation, ds/dt = s dP_int/dE at the chosen request
        s_state[0] *= 1.0 + dt[k] * sc_internal_power_de(u, e, c, r_sc, p_bp, eta)
        if reset:  # a state-constraint arc: the SC reaches its window, the costate restarts
            e_next = e - sc_internal_power(u, e, c, r_sc, p_bp, eta) * dt[k]
            tol = 1e-9 * e_max
            if e_next >= e_max - tol or e_next <= e_min + tol:
                s_state[0] = s_state[1]
    return u


@njit(cache=True)
def shot(s0, dynamic, reset, soc0, e0, p_d, cap, dt, c_i, wear, plant, profile, e_ref, gain, out):
    """One closed-loop run of the stage rule in the plant (physics.plant_step), compiled, with
    the factor s0 x profile[k] at stage k (profile all ones: a constant factor): returns
    (final SC energy [J], total shortfall [W]); ``out`` receives the plant's rows."""
    s_state = np.array([s0, s0])
    soc, e = soc0, e0
    short = 0.0
    for k in range(p_d.size):
        u = _decide(
            k, soc, e, p_d, cap, dt, s_state, dynamic, reset, c_i, wear, plant, profile, e_ref, gain
        )
        soc, e = plant_step(soc, e, u, 0.0, p_d[k], cap[k], dt[k], plant, out, k)
        short += out[k, SHORTFALL]
    return e, short


class ECMSPolicy(KernelPolicy):
    """ECMS with a given initial equivalence factor (see the module doc)."""

    def __init__(self, s0: float, dynamic: bool, reset_on_arcs: bool = True, profile=None,
                 track=None):  # fmt: skip
        super().__init__()
        self.s0, self.dynamic, self.reset_on_arcs = float(s0), bool(dynamic), bool(reset_on_arcs)
        self.profile = None if profile is None else np.asarray(profile, dtype=float)
        # (SC energy reference per stage [J], gain): the factor x exp(-gain dE / window)
        self.track = track

    def reset(self, problem) -> None:
        st = problem.stages
        self._s = np.array([self.s0, self.s0])
        self._kernel = _decide
        profile = np.ones(st.n) if self.profile is None else self.profile
        if profile.shape != (st.n,):
            raise InvalidParameterError(
                f"ecms: the factor profile has {profile.size} values for {st.n} stages"
            )
        e_ref, gain = _track_args(self.track, st.n)
        self._args = (st.P_D, st.brake_cap, st.dt, self._s, self.dynamic, self.reset_on_arcs,
                      problem.current_weight, wear_args(problem), problem.plant, profile, e_ref,
                      gain)  # fmt: skip
        self.warm_up(problem)
        self._s[0] = self.s0  # the warm-up call must not move the costate


def _tracking_gains(value) -> tuple[float, ...]:
    """The option tracking_gains as a tuple of floats, each in (0, 1000], 1 to 8 of them."""
    vals = value if isinstance(value, list | tuple) else [value]
    ok = 1 <= len(vals) <= MAX_TRACKING_GAINS and all(
        isinstance(g, int | float) and not isinstance(g, bool) and 0 < g <= 1e3 for g in vals
    )
    if not ok:
        raise InvalidParameterError(
            f"ecms: tracking_gains={value!r}; valid is 1 to {MAX_TRACKING_GAINS} gains, each "
            "0 < gain <= 1000 (a number or a list)"
        )
    return tuple(float(g) for g in vals)


def _track_args(track, n):
    """(e_ref [J] per stage, gain) for the kernels: no tracking is a zero gain."""
    if track is None:
        return np.zeros(n), 0.0
    e_ref, gain = track
    e_ref = np.ascontiguousarray(e_ref, dtype=float)
    if e_ref.shape != (n,):
        raise InvalidParameterError(
            f"ecms: the tracked SC energy has {e_ref.size} values for {n} stages"
        )
    return e_ref, float(gain)


def dual_guess(problem) -> float | None:
    """The convex relaxation's multipliers of the SC energy balance, averaged (J/J): solved
    here where it has not been for this problem (the relaxation alone, cached), so that the
    result never depends on what ran before on the same problem object (issue 12)."""
    from .convex import sc_dual

    try:
        return sc_dual(problem)  # an infeasible relaxation proves the problem infeasible: raised
    except SolverError:  # no relaxation to learn from: the shooting starts from 1.0
        return None


COSTATES = ("auto", "constant", "dynamic", "relaxation", "tracking")


MAX_TRACKING_GAINS = 8


def build(problem, *, s0, costate, arcs, max_shots, tolerance, search_shots, scan_shots, blend,
          tracking_gains):  # fmt: skip
    if costate not in COSTATES:
        raise InvalidParameterError(
            f"ecms: costate={costate!r}; valid: {', '.join(repr(c) for c in COSTATES)}"
        )
    if arcs not in ARCS:
        raise InvalidParameterError(f"ecms: arcs={arcs!r}; valid: {', '.join(ARCS)}")
    if not isinstance(blend, bool):
        raise InvalidParameterError(f"ecms: blend={blend!r}; valid: True or False")
    reset = arcs == "reset"
    # each shot is a closed-loop run of the route: at most MAX_SHOTS per phase
    shots = integer("ecms: max_shots", max_shots, minimum=4, maximum=MAX_SHOTS)
    search_shots = integer("ecms: search_shots", search_shots, minimum=0, maximum=MAX_SHOTS)
    scan_shots = integer("ecms: scan_shots", scan_shots, minimum=0, maximum=MAX_SHOTS)
    if scan_shots == 1:
        raise InvalidParameterError("ecms: scan_shots=1; valid: 0 (no scan) or at least 2")
    if s0 is not None and not (isinstance(s0, int | float) and math.isfinite(s0) and s0 > 0):
        raise InvalidParameterError(f"ecms: s0={s0!r}; valid is a finite factor > 0 (or None)")
    if not (isinstance(tolerance, int | float) and not isinstance(tolerance, bool)
            and 1e-12 <= tolerance < 1):  # fmt: skip
        raise InvalidParameterError(
            f"ecms: tolerance={tolerance!r}; valid is 1e-12 <= tolerance < 1"
        )
    guess = dual_guess(problem) if s0 is None else float(s0)
    if guess is not None and not (math.isfinite(guess) and guess > 0):
        guess = None  # a degenerate dual (no SC use at all): start from 1.0
    source = "given" if s0 is not None else ("convex dual" if guess is not None else "1.0")
    guess = 1.0 if guess is None else guess
    gains = _tracking_gains(tracking_gains)
    chosen = COSTATES[1:] if costate == "auto" else (costate,)
    modes = [(m, g) for m in chosen for g in (gains if m == "tracking" else (None,))]
    best, failures, runs = None, [], {}
    for mode, gain in modes:
        label = mode if gain is None else f"tracking (gain {gain:g})"
        profile, track = np.ones(problem.n), None
        if mode in ("relaxation", "tracking"):
            from .convex import joint_plan, relaxation_plan, sc_dual_profile

            shape = sc_dual_profile(problem)
            if shape is None:  # no dual to follow: the mode is the constant one
                failures.append((label, "the relaxation gives no finite dual"))
                continue
            profile = shape
            if mode == "tracking":  # the SC energy at the start of each stage of the plan of
                # the default bound's program (the relaxation alone's where that failed)
                ref = joint_plan(problem)
                ref = relaxation_plan(problem) if ref is None else ref
                track = (ref.e_sc[:-1], gain)
        try:
            run = _shoot(problem, mode == "dynamic", reset, guess, profile, shots, tolerance,
                         search_shots, scan_shots, blend, track)  # fmt: skip
        except SolverError as exc:
            failures.append((label, str(exc)))
            continue
        runs[label] = run["objective_J"]
        if best is None or run["objective_J"] < best["objective_J"]:
            best = dict(run, costate_used=label)
    if best is None:
        raise SolverError(failures[0][1] if len(failures) == 1 else "; ".join(
            f"costate {m}: {why}" for m, why in failures))  # fmt: skip
    policy = ECMSPolicy(best["s0"], best["dynamic"], reset, best["profile"], best["track"])
    policy.info = {k: v for k, v in best.items() if k not in ("profile", "dynamic", "track")}
    policy.info.update({"costate": costate, "arcs": arcs, "first_guess": guess,
                        "guess_from": source, "objective_by_costate_J": runs})  # fmt: skip
    return policy


def _shoot(problem, dynamic, reset, guess, profile, shots, tolerance, search_shots, scan_shots,
           blend, track=None):  # fmt: skip
    """Shooting on the initial factor for one costate model (formulations/ecms.md section 3):
    bracket and shrink to the smallest factor that meets the terminal condition, search the
    meeting factors for the least simulated objective, then (``blend``) the switch between the
    bracket's two factors. Returns a dict: objective_J, s0, profile, dynamic and the search's
    figures; raises SolverError where no factor meets the condition. ``track``: (the SC
    energy per stage [J] to track, gain) for the costate "tracking", None otherwise."""
    tried = []
    st = problem.stages
    plant = problem.plant
    out = np.empty((st.n, NCOL))
    tol = 1e-6 * problem.supercapacitor.energy_max_j
    e_ref, gain = _track_args(track, st.n)
    wear = wear_args(problem)

    e_req = problem.e_sc_terminal_min - tol
    misses_seen = []  # (factor, final energy above the requirement [J]) of the missing runs

    objective = {}  # factor -> simulated objective [J] of the runs that meet the condition

    def run(s, prof=profile):
        """One shot: (meets the terminal condition, final energy above the requirement [J]
        or NaN when the battery could not cover the demand, status); the objective of a
        meeting run with the route's profile is kept in ``objective``."""
        e_end, short = shot(s, dynamic, reset, problem.soc_batt_initial, problem.e_sc_initial,
                            st.P_D, st.brake_cap, st.dt, problem.current_weight, wear, plant,
                            prof, e_ref, gain, out)  # fmt: skip
        status = "infeasible" if short > 0 else ("ok" if e_end >= e_req else "terminal_violated")
        tried.append((s, status))
        if status == "ok" and prof is profile:
            objective[s] = problem.objective_j(out)
        above = e_end - e_req if short <= 0 else np.nan
        if status != "ok" and prof is profile:
            misses_seen.append((s, above))
        return status == "ok", above, status

    # bracket: lo misses the terminal condition (SC energy too cheap), hi meets it; the step
    # from the first guess grows (2 %, 4 %, 8 %, ...), so a good guess gives a narrow bracket
    ok, _, status = run(guess)
    lo = hi = guess
    grow = 0.02
    if ok:
        for _ in range(shots):
            cand = hi / (1.0 + grow)
            grow *= 2.0
            c_ok, _, status = run(cand)
            if c_ok:
                hi = cand
            else:
                lo = cand
                break
        else:
            lo = None  # even a very cheap SC meets the target: keep the cheapest tried
    else:
        for _ in range(shots):
            lo = hi
            # beyond 1e6 x the guess the rule already charges the SC whenever it can
            hi = min(hi * (1.0 + grow), guess * MAX_FACTOR_RATIO)
            grow *= 2.0
            ok, _, status = run(hi)
            if ok or hi >= guess * MAX_FACTOR_RATIO:
                break
        if not ok:
            why = ("the battery cannot cover the demand on that run" if status == "infeasible"
                   else "even the dearest SC energy leaves the SC short of it at the end")  # fmt: skip
            raise SolverError(
                f"ecms: no initial factor in {guess:.4g}..{hi:.4g} meets the terminal condition "
                f"'{problem.terminal_sc}' ({len(tried)} shots: {why}); the Hamiltonian rule "
                "cannot charge the SC in time on this route (dp or nlp can, where feasible)"
            )
    # shrink to the smallest factor that meets the condition. The misses' final energies are
    # informative (short of the requirement by a measurable amount), the meets' may saturate
    # (an SC that ends full), so the zero of the secant through the two largest misses
    # predicts the smallest meeting factor: probe just above it, then just below it.
    # Bisection where there is no such secant (fewer than two misses with a final energy, a
    # miss side that does not rise, a prediction outside the bracket, a jump of the map).
    # Only a meeting run becomes hi, so the factor returned always meets the condition.
    if lo is not None:
        up = True
        for _ in range(shots):
            if hi - lo <= tolerance * hi:
                break
            width = hi - lo
            mid = None
            misses = sorted((x, g) for x, g in misses_seen if x <= lo and np.isfinite(g))[-2:]
            if len(misses) == 2 and misses[1][1] > misses[0][1]:
                (s1, g1), (s2, g2) = misses
                pred = s2 - g2 * (s2 - s1) / (g2 - g1)
                if lo < pred < hi:
                    mid = pred * (1.0 + 0.4 * tolerance if up else 1.0 - 0.4 * tolerance)
                    mid = min(max(mid, lo + 1e-3 * width), hi - 1e-3 * width)
            if mid is None:
                mid = lo + 0.5 * width
            m_ok, _, _ = run(mid)
            if m_ok:
                hi, up = mid, False
            else:
                lo, up = mid, True
    # PMP with a terminal inequality: the factor's multiplier is zero where the condition
    # does not bind (always under "free", whose floor is the window's, which the plant keeps
    # anyway), so the smallest meeting factor is optimal only where it binds. Among the
    # meeting factors, the one of least simulated objective: a golden-section search in
    # log s over [smallest meeting factor (or the guess / 64), guess x 8]
    a_lo = math.log(hi if lo is not None else guess / 64.0)
    a_hi = max(math.log(guess * 8.0), a_lo + math.log(8.0))
    best_s = hi

    def cost(a):
        s_ = math.exp(a)
        if s_ not in objective:
            run(s_)
        return objective.get(s_, np.inf)

    if scan_shots:  # a log-spaced scan first (the map from s0 to the objective has jumps and
        # narrow valleys), then the golden section between the best point's neighbours
        grid = np.linspace(a_lo, a_hi, scan_shots)
        vals = [cost(a) for a in grid]
        i = int(np.argmin(vals))
        a_lo, a_hi = grid[max(i - 1, 0)], grid[min(i + 1, scan_shots - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = a_hi - g * (a_hi - a_lo), a_lo + g * (a_hi - a_lo)
    f1, f2 = (cost(x1), cost(x2)) if search_shots or scan_shots else (np.inf, np.inf)
    for _ in range(search_shots):
        if f1 <= f2:
            a_hi, x2, f2 = x2, x1, f1
            x1 = a_hi - g * (a_hi - a_lo)
            f1 = cost(x1)
        else:
            a_lo, x1, f1 = x1, x2, f2
            x2 = a_lo + g * (a_hi - a_lo)
            f2 = cost(x2)
    if objective:
        best_s = min(objective, key=objective.get)
    searched = best_s != hi
    best_j = objective.get(best_s, np.inf)
    best_profile, best_factor, switch = profile, best_s, None
    if blend and lo is not None:
        # the terminal condition binds and the map from s0 to the final energy jumps over the
        # requirement between lo (misses) and hi (meets): the factor hi on the stages before a
        # switch k and lo after it (or lo, then hi) moves the final energy in one-stage steps;
        # a bisection on k finds the switch nearest the miss that still meets
        stage = np.arange(st.n)
        for first, then in ((hi, lo), (lo, hi)):

            def prof_at(k_sw, first=first, then=then):
                return profile * np.where(stage < k_sw, first, then)

            good, bad = (st.n, 0) if first == hi else (0, st.n)  # all hi meets, all lo misses
            while abs(good - bad) > 1:
                mid = (good + bad) // 2
                if run(1.0, prof_at(mid))[0]:
                    good = mid
                else:
                    bad = mid
            if not run(1.0, prof_at(good))[0]:
                continue
            j = problem.objective_j(out)
            if j < best_j:
                best_j, best_profile, best_factor = j, prof_at(good), 1.0
                switch = {"stage": int(good), "first": float(first), "then": float(then)}
    return {"objective_J": best_j, "s0": best_factor, "profile": best_profile,
            "dynamic": dynamic, "track": track, "smallest_meeting_s0": hi, "searched": searched,
            "blend": switch, "shots": len(tried),
            "bracket_rel_width": None if lo is None else (hi - lo) / hi}  # fmt: skip


register(
    "ecms",
    build,
    knows="route",
    description="PMP / ECMS: each stage minimises its Hamiltonian exactly; the initial "
    "equivalence factor is shot so that the terminal SC condition holds",
    options={
        "s0": (
            None,
            "first guess of the initial factor (None: the dual of the relaxation alone, "
            "solved here unless a call already did for this problem; 1.0 where it fails)",
        ),
        "costate": (
            "auto",
            "'constant', 'dynamic' (ds/dt = s dP_int/dE), 'relaxation' (the shape of the "
            "relaxation's multipliers along the route, times a shot factor), 'tracking' (the "
            "same, times exp(-tracking_gain (E - E_ref) / window) with E_ref the SC energy of "
            "convex's plan, the default bound's program, one run per gain) or 'auto' (all of "
            "them, the least simulated objective)",
        ),
        "tracking_gains": (
            (0.5, 2.0),
            "gains of costate 'tracking' per SC window, each shot on its own (a deviation of "
            "a tenth of the window changes the factor by exp(-0.2) at gain 2)",
        ),
        "arcs": (
            "reset",
            "dynamic costate on a state-constraint arc (the SC reaching its window): "
            "'reset' to s0, or 'none'",
        ),
        "max_shots": (40, "closed-loop runs at most per phase (bracket, then shrinking)"),
        "tolerance": (1e-3, "relative width of the final bracket of s0"),
        "scan_shots": (
            48,
            "log-spaced factors scanned for the least simulated objective before the "
            "golden section (0: golden section over the whole range)",
        ),
        "search_shots": (
            16,
            "golden-section steps over the meeting factors for the least simulated "
            "objective (0 with scan_shots=0: no search, the smallest meeting factor, "
            "optimal where the terminal condition binds)",
        ),
        "blend": (
            True,
            "where the terminal condition binds, also try the bracket's two factors switched "
            "at one stage (the final energy jumps over the requirement with a single factor)",
        ),
    },
    formulation="ecms.md",
)
