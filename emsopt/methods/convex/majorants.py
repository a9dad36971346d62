"""The converter's concave majorant (formulations/convex.md 2.4) and the bounds on its map's
curvature (2b): functions of the component objects, no copied numbers."""

from __future__ import annotations

import numpy as np

from ...errors import SolverError
from ...physics import converter_bus_power, converter_sc_power

# the most hull lines of the converter majorant on one run of consecutive hull edges
LINES_PER_RUN = 32


def converter_majorant(converter, samples: int = 4001, tol_w: float = 0.05):
    """A concave majorant g_hat >= g of the plant's bus power g(P_sc) on the converter's SC-side
    range, as the minimum of few pieces: where the efficiency falls with power (slope s < 0)
    g is concave and its own formula is used (``("dis", b, -s)``: g = b x / (1 - s x);
    ``("chg", b, -s)``: g = (sqrt(b^2 + 4 |s| x) - b) / (2 |s|) for x < 0); where it rises,
    g is convex and its concave hull is chords (``("line", a, c)``: g_hat = a x + c).
    An analytic piece is kept only where its efficiency line lies above the map's efficiency
    on the whole range (exact: both piecewise linear) and a dense sample agrees. The lines are
    hull edges (each above every sample), at most LINES_PER_RUN per run of consecutive edges
    (where g is concave and no analytic piece holds), each lifted by what g can rise above it
    on a ten times denser sample: the sample's excess plus h^2 / 8 max(-g'', 0) between its
    points (converter_curvature). Needs a map that converter.check_monotone_map accepts (the
    SC-side range [P_sc(-rated), P_sc(rated)] is then the image of the rating). Returns
    (pieces, lo, hi, margin [W], deficit) with margin the largest lift and deficit the largest
    g_hat - g on the dense sample [W]."""
    p_bp, eta, p_rated = converter.kernel_args()
    lo = converter_sc_power(-p_rated, p_bp, eta)
    hi = converter_sc_power(p_rated, p_bp, eta)
    g_of = np.vectorize(lambda v: converter_bus_power(v, p_bp, eta))
    knots = np.concatenate((p_bp / eta, -p_bp * eta, [0.0]))  # the map's kinks on the SC side
    knots = knots[(knots >= lo) & (knots <= hi)]
    dense = np.unique(np.concatenate((np.linspace(lo, hi, 10 * samples + 1), knots)))
    g = g_of(dense)
    pieces, values = [], []
    slopes = np.append(np.diff(eta) / np.diff(p_bp), 0.0)
    inter = eta - slopes * p_bp
    for m in range(p_bp.size):  # the analytic concave pieces
        s_m, b_m = slopes[m], inter[m]
        if s_m >= 0.0:
            continue
        for kind in ("dis", "chg"):
            if (kind, b_m, -s_m) in pieces:
                continue
            val = _piece_value((kind, b_m, -s_m), dense)
            # the inverse form used in the program, sigma P^2 + b P <= x for "chg" and
            # P / (b - sigma P) <= x for "dis", is equivalent only where that map rises
            # (P >= -b / (2 sigma), P < b / sigma) and the root is real: on the whole range
            rises = p_rated < (b_m / (2.0 * -s_m) if kind == "chg" else b_m / -s_m)
            real = kind == "dis" or b_m * b_m + 4.0 * -s_m * lo >= 0.0
            # exact: on its own side the piece is the map of the efficiency line b + s P, which
            # majorises the map iff the line lies above eta on [0, rated]; on the other side
            # (a "dis" piece at x < 0, a "chg" piece at x > 0) it majorises the map iff
            # eta(P) (b - s P) <= 1 on [0, rated] (formulations/convex.md 2.4). Both sides are
            # piecewise linear or quadratic in P: checked at the breakpoints, the rating and
            # the stationary points, not sampled
            pts = np.append(p_bp[p_bp <= p_rated], p_rated)
            above = np.all(np.interp(pts, p_bp, eta) <= b_m + s_m * pts + 1e-12)
            other = _max_product(p_bp, eta, p_rated, b_m, -s_m) <= 1.0 + 1e-12
            if rises and real and above and other:
                pieces.append((kind, b_m, -s_m))
                values.append(val)
    # hull lines where the analytic pieces do not already follow g
    knots = np.concatenate((p_bp / eta, -p_bp * eta))
    x = np.unique(
        np.concatenate((np.linspace(lo, hi, samples), knots[(knots >= lo) & (knots <= hi)]))
    )
    y = g_of(x)
    hull = _upper_hull(x, y)
    covered = np.min(values, axis=0) if values else np.full(dense.size, np.inf)
    loose = dense[covered - g > tol_w]
    # the hull edges [x_i0, x_i1] (closed) that hold a loose point
    xh = x[hull]
    edges = np.unique(np.concatenate((np.searchsorted(xh, loose, side="left") - 1,
                                      np.searchsorted(xh, loose, side="right") - 1)))  # fmt: skip
    edges = edges[(edges >= 0) & (edges < hull.size - 1)]
    # Every hull edge's line lies above every sample, so any subset of them still majorises
    # the samples; where g is concave and no analytic piece holds, the hull follows g sample
    # by sample, and a run of consecutive edges is thinned to at most LINES_PER_RUN lines,
    # within the least tolerance that needs no more: the count grows with the map's
    # segments, not with its curvature
    lines = []
    for run in np.split(edges, np.flatnonzero(np.diff(edges) > 1) + 1):
        if run.size == 0:
            continue
        i0, i1 = hull[run], hull[run + 1]
        a = (y[i1] - y[i0]) / (x[i1] - x[i0])
        c = y[i0] - a * x[i0]
        eps = tol_w
        keep = _thin_lines(a, c, xh, y[hull], eps)
        while keep.size > LINES_PER_RUN:
            eps *= 2.0
            keep = _thin_lines(a, c, xh, y[hull], eps)
        lines += [(float(a[j]), float(c[j])) for j in keep]
    margin = 0.0
    if lines:
        # each line is lifted by what g can rise above it between two dense samples (the
        # kinks are among them): on an interval g <= its chord + h^2 / 8 max(-g'', 0)
        # (converter_curvature: the map's own second derivative, exact), and chord - line is
        # linear, so largest at an end
        _, down, _ = converter_curvature(dense, p_bp, eta)
        h = np.diff(dense)
        bend = down * h**2 / 8.0
        lifted = []
        for a_m, c_m in lines:
            over = g - (a_m * dense + c_m)
            # also g <= g_j+1 on the interval (g rises) and the line >= its left end (a > 0):
            # g - l <= over_j+1 + a h, finite where the curvature is not (a map at the
            # guard's limit, d(P eta)/dP -> 0 at a segment's end)
            per = np.minimum(np.maximum(over[:-1], over[1:]) + bend, over[1:] + abs(a_m) * h)
            lift = max(float(np.max(per)), 0.0)
            lift += 1e-9 * p_rated
            margin = max(margin, lift)
            lifted.append(("line", a_m, c_m + lift))
        pieces += lifted
    g_hat = np.min([_piece_value(pc, dense) for pc in pieces], axis=0)
    # cannot happen by construction (rounding aside); never run without it
    if not np.all(g_hat >= g - 1e-9 * p_rated - 1e-6):
        raise SolverError("convex: the converter majorant lies below the map (a bug)")
    return pieces, lo, hi, margin, float(np.max(g_hat - g))


def _max_product(p_bp, eta, p_rated, b, sigma):
    """max over P in [0, p_rated] of eta(P) (b + sigma P) [-], eta the converter's piecewise
    linear map (constant beyond its last breakpoint): a quadratic on each piece, so its largest
    value is at a piece's end or at its stationary point."""
    pts = np.unique(np.append(p_bp[p_bp < p_rated], p_rated))
    e = np.interp(pts, p_bp, eta)
    best = float(np.max(e * (b + sigma * pts)))
    for p0, p1, e0, e1 in zip(pts[:-1], pts[1:], e[:-1], e[1:]):
        s = (e1 - e0) / (p1 - p0)  # eta = e0 + s (P - p0); d/dP (eta (b + sigma P)) = 0 at:
        if s != 0.0 and sigma != 0.0:
            q = ((s * p0 - e0) * sigma - s * b) / (2.0 * s * sigma)
            if p0 < q < p1:
                best = max(best, (e0 + s * (q - p0)) * (b + sigma * q))
    return best


def _thin_lines(a, c, xh, yh, eps):
    """Indices of the fewest of the lines a x + c (consecutive edges of an upper concave hull
    with vertices (xh, yh), slopes falling) whose minimum stays within eps [W] of the hull,
    first and last kept (greedy: from a kept line, the farthest next one whose crossing with
    it lies within eps of the hull; the excess grows with the distance, so bisection)."""
    m = a.size
    keep = [0]
    i = 0
    while i < m - 1:
        lo_j, hi_j = i + 1, m - 1  # lo_j is always acceptable (adjacent edges cross on the hull)
        while lo_j < hi_j:
            j = (lo_j + hi_j + 1) // 2
            xc = (c[j] - c[i]) / (a[i] - a[j]) if a[i] > a[j] else xh[0]
            if a[i] * xc + c[i] - np.interp(xc, xh, yh) <= eps:
                lo_j = j
            else:
                hi_j = j - 1
        i = lo_j
        keep.append(i)
    return np.array(keep, dtype=int)


def _piece_value(piece, x):
    kind, a, c = piece
    if kind == "line":
        return a * x + c
    if kind == "dis":  # b x / (1 + sigma x)
        return a * x / (1.0 + c * x)
    with np.errstate(invalid="ignore"):  # NaN where the root is not real: the piece fails
        # "chg": (sqrt(a^2 + 4 c x) - a) / (2 c), written free of cancellation (c may be tiny)
        return 2.0 * x / (a + np.sqrt(a * a + 4.0 * c * x))


def _upper_hull(x, y):
    """Indices of the upper concave hull of points sorted by x (Andrew's monotone chain)."""
    hull: list[int] = []
    for i in range(x.size):
        while len(hull) >= 2:
            i0, i1 = hull[-2], hull[-1]
            # drop i1 if it lies on or below the chord i0 -> i
            if (y[i1] - y[i0]) * (x[i] - x[i0]) <= (y[i] - y[i0]) * (x[i1] - x[i0]):
                hull.pop()
            else:
                break
        hull.append(i)
    return np.array(hull)


def converter_curvature(x, p_bp, eta):
    """(up, down, slope): for each interval [x_i, x_i+1] of sorted SC-side powers x [W] with
    the converter map's kinks among them, upper bounds on max(g'', 0) and max(-g'', 0) [1/W]
    and on g' [-] of the bus-power map g over the interval. On a segment where
    eta = b + s |P_cv|: discharging g = b x / (1 - s x), g' = b / (1 - s x)^2,
    g'' = 2 b s / (1 - s x)^3; charging g' = 1 / sqrt(b^2 - 4 s x), g'' = 2 s / (b^2 - 4 s x)^1.5;
    beyond the last breakpoint g is linear. g' and |g''| are monotone on a segment, so the
    larger of their two end values bounds them: exact, not sampled."""
    x = np.asarray(x, dtype=float)
    p_bp, eta = np.asarray(p_bp, dtype=float), np.asarray(eta, dtype=float)
    slopes = np.diff(eta) / np.diff(p_bp)
    icpt = eta[:-1] - slopes * p_bp[:-1]
    mid = 0.5 * (x[1:] + x[:-1])
    dis = mid >= 0.0
    # the segment of each interval, from its midpoint (the kinks are samples: no interval
    # straddles one); index p_bp.size - 1 = beyond the last breakpoint (linear, g'' = 0)
    seg = np.where(
        dis,
        np.searchsorted(p_bp[1:] / eta[1:], mid, side="left"),
        np.searchsorted(p_bp[1:] * eta[1:], -mid, side="left"),
    )
    inside = seg < slopes.size
    sg = np.where(inside, slopes[np.minimum(seg, slopes.size - 1)], 0.0)
    bg = np.where(inside, icpt[np.minimum(seg, slopes.size - 1)], eta[-1])
    g1 = np.zeros(mid.size)
    g2 = np.zeros((2, mid.size))
    for e, end in enumerate((x[:-1], x[1:])):
        with np.errstate(divide="ignore", invalid="ignore"):
            dsc = np.maximum(bg * bg - 4.0 * sg * end, 1e-300)
            d1 = np.where(dis, bg / (1.0 - sg * end) ** 2, 1.0 / np.sqrt(dsc))
            d2 = np.where(dis, 2.0 * bg * sg / (1.0 - sg * end) ** 3, 2.0 * sg / dsc**1.5)
        g1 = np.maximum(g1, d1)
        g2[e] = np.where(sg != 0.0, d2, 0.0)
    return (np.maximum(g2.max(axis=0), 0.0), np.maximum(-g2.min(axis=0), 0.0), g1)
