"""``convex`` (a package: majorants, band, envelope, relaxation, method, blocks, grid_bound): the
full-horizon convex relaxation of the plant, its certified lower bound and its plan
(architecture.md section 5; the mathematics and why the bound holds: ``formulations/convex.md``).

Variables per stage (scaled to 100 kW and 1 MJ so that long routes stay well conditioned): SC
internal, terminal and bus-side (converter) power, friction brake power, battery chemical
power, SC energy. Every loss is replaced by a convex function that is never larger than the
plant's anywhere in the operating window, and each equality by the inequality in the
direction that lets the relaxed system waste power:

* SC (exact in energy coordinates, Murgovski et al.): P_sc <= P_int - R_sc C P_int^2 / (2E),
  a rotated cone in (P_int, E, P_int - P_sc); |I_sc| <= I_max as P_int^2 <= (2 I_max^2 / C) E;
  the real root as P_int <= E / (R_sc C).
* Converter: P_cv <= g_hat(P_sc), g_hat a concave majorant of the plant's bus-power map g
  (the converter loss by its convex minorant): the map's own concave pieces where their
  efficiency line lies above the map's, hull chords lifted by a dense sample's excess and the
  map's exact curvature between samples.
* Battery: P_B <= P_chem - kappa P_chem^2, kappa the least R / Voc^2 over the battery's SoC
  window (P_B = P_chem - (R / Voc^2) P_chem^2 exactly at any SoC); P_chem >= -Voc_max I_chg.
* Balance: P_B = P_D - P_cv + P_brake with 0 <= P_brake <= the stage's brake capacity.

* Joint envelope (default): P_chem >= per-stage lines below the battery's cost through the
  converter's exact map, at the least R / Voc^2 of the stage's battery SoC band; the band holds
  for every trajectory no worse than a first pass's simulated plan (soc_band).

Every plant trajectory (no worse than that plan, for the envelope) is feasible for the
relaxation with the same or a larger objective, so its optimum (less the solver's gap
tolerance) is a lower bound on the optimum, hence on the simulated objective of every feasible
policy. All constraints are vectorised over the stages (one cone per family).

``grid_lower_bound`` (grid_bound.py) is a second certified bound, not convex: DP over cells of
SC energy with the battery's cost through the converter bounded per cell pair, which sees the
converter's light-load nonconvexity that every convex program time-shares away
(formulations/grid_bound.md).
"""

from __future__ import annotations

from ..policies import EnergyTrackingPolicy  # noqa: F401
from . import band, blocks, envelope, grid_bound, majorants, method, relaxation  # noqa: F401, E402
from .band import (  # noqa: F401
    _chem_floor,
    _soc_grid_energy,
    battery_energy_majorant,
    battery_energy_shortfall,
    battery_kappa,
    battery_power_max,
    chemical_energy_bounds,
    soc_band,
)
from .blocks import BlockBound, block_bound  # noqa: F401
from .envelope import (  # noqa: F401
    ENVELOPE_OFFSET_W,
    joint_envelope,
)
from .grid_bound import GRID_BOUND_POINTS, grid_lower_bound  # noqa: F401
from .majorants import (  # noqa: F401
    LINES_PER_RUN,
    _max_product,
    _piece_value,
    _thin_lines,
    _upper_hull,
    converter_curvature,
    converter_majorant,
)
from .relaxation import (  # noqa: F401
    E0,
    GAP_RTOL,
    INACCURATE_RTOL,
    INTERNAL_EPS_W,
    P0,
    Relaxation,
    bound_status,
    joint_plan,
    lower_bound,
    plan_upper_bound,
    relaxation_plan,
    sc_dual,
    sc_dual_profile,
    terminal_energy,
)
