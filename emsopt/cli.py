"""Command line: ``emsopt scenarios | methods | solve | compare | pareto | sweep | family``
(architecture.md section 6).

A user's mistake prints one line ``emsopt: error: ...`` and exits with status 2; a result that
is not feasible makes ``solve`` exit with status 1.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import tomllib
from pathlib import Path

from .errors import EmsoptError, InvalidParameterError


def _pairs(items, what, form="KEY=VALUE"):
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InvalidParameterError(f"{what} '{item}': expected {form}")
        out[key.strip()] = value.strip()
    return out


def _parse_value(raw: str):
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return raw


def _split_values(raw: str) -> list[str]:
    """V1,V2,... split at the commas outside brackets, braces and quotes, so that a value may
    be a TOML array or inline table (``nlp.ipopt={max_iter=50, tol=1e-6}``)."""
    out, depth, quote, cur = [], 0, "", []
    for ch in raw:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return [v for v in out if v]


def _method_options(items, methods):
    per = {}
    for key, raw in _pairs(items, "--option", "METHOD.KEY=VALUE").items():
        method, sep, name = key.partition(".")
        if not sep or not name:
            raise InvalidParameterError(f"--option '{key}={raw}': expected METHOD.KEY=VALUE")
        if method not in methods:
            raise InvalidParameterError(
                f"--option '{key}': method '{method}' is not among the methods run "
                f"({', '.join(methods)})"
            )
        per.setdefault(method, {})[name] = _parse_value(raw)
    return per


def _problem(args):
    from .scenario import load_scenario

    return load_scenario(args.scenario, _pairs(args.set, "--set")).problem()


def cmd_scenarios(args):
    from .scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        print(f"{name:<20} {load_scenario(name).data.get('description', '')}")
    return 0


def cmd_methods(args):
    from .methods import get_method, method_names

    for name in method_names():
        spec = get_method(name)
        print(f"{name:<24} [{spec.knows}] {spec.description}")
        for opt, (default, doc) in spec.options.items():
            print(f"{'':<26}{opt} = {default!r}: {doc}")
    return 0


def cmd_solve(args):
    from .solve import solve

    problem = _problem(args)
    options = _method_options(args.option, [args.method]).get(args.method, {})
    for flag in ("json", "csv", "plot"):  # before the run: an output that cannot be written
        _check_output(getattr(args, flag), f"--{flag}")
    result = solve(problem, args.method, **options)
    print(problem.describe())
    print(result.summary())
    if args.json:
        import json

        _make_folder(args.json).write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    if args.csv:
        result.to_pandas().to_csv(_make_folder(args.csv), index=False)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        result.plot().savefig(_make_folder(args.plot), dpi=120)
    if not result.feasible:
        print(f"emsopt: {args.method} is not feasible on {problem.name}: {result.status}",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


def cmd_compare(args):
    from .comparison import compare, compare_sweep
    from .methods import method_names
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario, _pairs(args.set, "--set"))
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
    if args.methods is not None and not methods:
        raise InvalidParameterError(f"--methods '{args.methods}': no method name given")
    names = methods or method_names()
    per = _method_options(args.option, names)
    if args.report:
        if args.sweep:
            raise InvalidParameterError("--report: one report per comparison; not with --sweep")
        if Path(args.report).suffix.lower() not in (".html", ".htm"):
            raise InvalidParameterError(f"--report: '{args.report}' should end in .html")

    def prepare_outputs():  # before the run: an output that cannot be written
        _check_output(args.report, "--report")
        _check_output(args.json, "--json")
        if args.out:
            _check_output(str(Path(args.out) / "comparison.csv"), "--out")

    if args.sweep:
        if len(args.sweep) > 1:
            raise InvalidParameterError("--sweep: give one KEY=V1,V2,... (a key swept twice?)")
        key, raw = next(iter(_pairs(args.sweep, "--sweep", "KEY=V1,V2,...").items()))
        values = [_parse_value(v) for v in _split_values(raw)]
        prepare_outputs()
        comp = compare_sweep(scenario, key, values, names, progress=_progress, **per)
        print(comp.comparisons[0].problem.describe())
    else:
        problem = scenario.problem()
        prepare_outputs()
        print(problem.describe())
        comp = compare(problem, names, progress=_progress, **per)
    print(comp.format_thesis() if args.layout == "thesis" else comp.format_table())
    written = []
    if args.out:
        out = Path(args.out)
        _make_folder(out / "comparison.csv")
        comp.to_csv(out / "comparison.csv")
        comp.to_json(out / "comparison.json")
        comp.thesis_table().to_csv(out / "thesis_table.csv")
        written += [out / "comparison.csv", out / "comparison.json", out / "thesis_table.csv"]
        if not args.sweep:
            import matplotlib

            matplotlib.use("Agg")
            comp.plot().savefig(out / "comparison.png", dpi=110)
            written.append(out / "comparison.png")
    if args.json:
        comp.to_json(_make_folder(args.json))
        written.append(Path(args.json))
    if args.report:
        try:
            written.append(Path(comp.report(_make_folder(args.report))))
        except Exception as exc:  # a figure that cannot be drawn must not lose the run
            done = ", ".join(str(w) for w in written) or "nothing else"
            print(f"emsopt: error: report: {type(exc).__name__}: {' '.join(str(exc).split())}; "
                  f"wrote {done}", file=sys.stderr)  # fmt: skip
            return 2
    if written:
        print("wrote " + ", ".join(str(w) for w in written))
    return 0


def cmd_pareto(args):
    from .pareto import BASELINES, DEFAULT_METHODS, check_arguments, pareto
    from .scenario import load_scenario

    scenario = load_scenario(args.scenario, _pairs(args.set, "--set"))
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else list(
        DEFAULT_METHODS)  # fmt: skip
    baselines = list(BASELINES) if args.baselines is None else [
        m.strip() for m in args.baselines.split(",") if m.strip()]  # fmt: skip
    per = _method_options(args.option, methods + baselines)
    weights = _split_values(args.weights) if args.weights else None
    for flag in ("report", "csv", "plot"):  # before the run: an output that cannot be written
        _check_output(getattr(args, flag), f"--{flag}")
    if args.report and Path(args.report).suffix.lower() not in (".html", ".htm"):
        raise InvalidParameterError(f"--report: '{args.report}' should end in .html")
    problem, methods, weights, baselines = check_arguments(scenario.problem(), methods, weights,
                                                           baselines, per)  # fmt: skip
    print(problem.describe())
    front = pareto(problem, methods, weights, baselines=baselines, progress=_progress,
                   joint_bound=not args.plain_bound, grid_points=args.grid_bound, **per)  # fmt: skip
    print(front.format_table())
    bad = front.violations()
    written = []
    if args.csv:
        front.to_pandas().to_csv(_make_folder(args.csv), index=False)
        written.append(args.csv)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        front.plot().savefig(_make_folder(args.plot), dpi=120)
        written.append(args.plot)
    if args.report:
        written.append(front.report(_make_folder(args.report)))
    if written:
        print("wrote " + ", ".join(str(w) for w in written))
    if len(bad):
        print(f"emsopt: {', '.join(bad['method'])} below the certified frontier (a bug; please "
              "report it)", file=sys.stderr)  # fmt: skip
        return 1
    return 0


def cmd_family(args):
    from .family import GRID_POINTS, bound_counts, parse_seeds, run_family, summary

    seeds = parse_seeds(args.seeds)
    methods = [x.strip() for x in args.methods.split(",") if x.strip()]
    per = _method_options(args.option, methods)
    df = run_family(seeds, methods, out=args.out, kind=args.kind, method_options=per,
                    scheduler=args.scheduler, workers=args.workers,
                    threads_per_worker=args.threads, bound=not args.no_bound,
                    retry_failed=args.retry_failed,
                    grid_points=GRID_POINTS if args.grid_bound is None else args.grid_bound)  # fmt: skip
    table = summary(df)
    print(f"family {args.kind}, {len(seeds)} seeds: gap to the certified bound over the ok rows")
    print(table.to_string(float_format=lambda v: f"{v:.4f}"))
    if not args.no_bound:
        counts = bound_counts(df)
        print("bound: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + " (problems)")
    print(f"{len(df)} rows in {args.out}")
    return 0


def cmd_bound(args):
    import time

    from .methods.convex import bound_status, lower_bound

    if args.blocks is None and (args.workers != 2 or args.scheduler or args.overlap is not None):
        raise InvalidParameterError(
            "bound: --workers, --scheduler and --overlap apply to the bound by blocks; give "
            "--blocks N as well"
        )
    if args.blocks is not None and args.plain:
        raise InvalidParameterError("bound: --plain is the monolithic relaxation alone; the "
                                    "bound by blocks takes the joint envelope")  # fmt: skip
    problem = _problem(args)
    _check_output(args.json, "--json")
    print(problem.describe())
    t0 = time.perf_counter()
    out = {"scenario": problem.name, "stages": problem.n}
    if args.blocks is None:
        value = lower_bound(problem, joint=not args.plain)
        status = bound_status(problem, joint=not args.plain)
        how = "the relaxation alone" if args.plain else "the joint envelope on the SoC band"
        print(f"bound: {value / 3.6e6:.6f} kWh ({how}; {status}) in "
              f"{time.perf_counter() - t0:.1f} s")  # fmt: skip
        out.update(bound_J=value, status=status, method="monolithic", plain=bool(args.plain))
    else:
        from .cluster import dask_client
        from .methods.convex.blocks import DEFAULT_OVERLAP_STAGES, block_bound

        overlap = DEFAULT_OVERLAP_STAGES if args.overlap is None else args.overlap
        with dask_client(args.scheduler, args.workers, "bound") as client:
            b = block_bound(problem, block_stages=args.blocks, overlap_stages=overlap,
                            client=client)  # fmt: skip
        where = args.scheduler or f"{args.workers} local workers"
        prices = (f"; d(optimum)/d(SC energy) at the cuts {b.prices.min():.4f} to "
                  f"{b.prices.max():.4f} J/J" if b.prices.size else "; one block")  # fmt: skip
        print(f"bound: {b.value_J / 3.6e6:.6f} kWh by {b.cuts.size + 1} blocks of at most "
              f"{args.blocks} stages on {where} in {time.perf_counter() - t0:.1f} s "
              f"(upper bound {b.upper_bound_J / 3.6e6:.6f} kWh{prices})")  # fmt: skip
        out.update(bound_J=b.value_J, status=",".join(sorted(set(b.statuses))),
                   method="blocks", blocks=b.cuts.size + 1, cuts=b.cuts.tolist(),
                   prices=b.prices.tolist(), z_prices=b.z_prices.tolist(),
                   upper_bound_J=b.upper_bound_J, seconds=b.seconds)  # fmt: skip
    out["seconds_total"] = time.perf_counter() - t0
    if args.json:
        import json

        _make_folder(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


def cmd_size(args):
    import contextlib

    from .scenario import load_scenario
    from .sizing import size

    def strings(flag, text):
        lo, sep, hi = (text or "").partition(":")
        try:
            if not sep:
                raise ValueError
            return (int(lo), int(hi))
        except ValueError:
            raise InvalidParameterError(
                f"{flag}: got {text!r}; valid: LOW:HIGH, e.g. 1:8"
            ) from None

    rng = strings("--strings", args.strings)
    for flag in ("csv", "plot"):
        _check_output(getattr(args, flag), f"--{flag}")
    scenario = load_scenario(args.scenario, _pairs(args.set, "--set"))
    opts = {"strings": rng, "dp": args.dp, "curve": not args.no_curve,
            "battery_wear": args.battery_wear}  # fmt: skip
    if args.battery_strings is not None:
        opts["battery_strings"] = strings("--battery-strings", args.battery_strings)
    for key in ("trips", "life_km", "energy_price_eur_per_kwh", "cell_price_eur",
                "battery_price_eur_per_kwh"):  # fmt: skip
        if getattr(args, key) is not None:
            opts[key] = getattr(args, key)
    parallel = args.scheduler or args.workers > 1
    if parallel:
        from .cluster import dask_client

        ctx = dask_client(args.scheduler, args.workers, "size")
    else:
        ctx = contextlib.nullcontext(None)
    with ctx as client:
        z = size(scenario, client=client, **opts)
    st = z.settings
    print(f"{st['scenario']}: {st['trips']:.0f} trips, energy at "
          f"{st['energy_price_eur_per_kwh']} EUR/kWh, cells at {st['cell_price_eur']} EUR "
          f"({st['cells_series']} a string)")  # fmt: skip
    if z.battery_strings_continuous is not None:
        print(f"battery: {st['battery_string_kwh']:.1f} kWh a string at "
              f"{st['battery_price_eur_per_kwh']} EUR/kWh ({st['battery_string_eur']:.0f} EUR)")  # fmt: skip
    print(z.format_table())
    best = f"; dp's best {z.best_strings} strings" if z.best_strings is not None else ""
    battery = ""
    if z.battery_strings_continuous is not None:
        battery = (f" and {z.battery_strings_continuous:.3f} battery strings (neighbours "
                   f"{', '.join(map(str, z.battery_neighbours))})")  # fmt: skip
        if z.best_battery_strings is not None:
            best += f" and {z.best_battery_strings} battery strings"
    print(f"joint program: {z.strings_continuous:.3f} strings (integer neighbours "
          f"{', '.join(map(str, z.neighbours))}){battery}, certified total cost >= "
          f"{z.bound_eur / 1e3:.3f} kEUR for every size{best}; {z.seconds['total']:.1f} s")  # fmt: skip
    if args.csv:
        z.to_pandas().to_csv(_make_folder(args.csv), index=False)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        z.plot().savefig(_make_folder(args.plot), dpi=120)
    return 0


def cmd_sweep(args):
    from .sweep import sweep

    scenarios = [x.strip() for x in args.scenarios.split(",") if x.strip()]
    methods = [x.strip() for x in args.methods.split(",") if x.strip()]
    params = {}
    keys = [item.partition("=")[0].strip() for item in args.param or []]
    if len(set(keys)) < len(keys):
        raise InvalidParameterError("--param: a key given twice; give KEY=V1,V2,... once")
    for key, raw in _pairs(args.param, "--param", "KEY=V1,V2,...").items():
        params[key] = [_parse_value(v) for v in _split_values(raw)]
    per = _method_options(args.option, methods)
    df = sweep(scenarios, methods, params, out=args.out, method_options=per,
               scheduler=args.scheduler, workers=args.workers,
               threads_per_worker=args.threads, bound=not args.no_bound,
               retry_failed=args.retry_failed)  # fmt: skip
    cols = ["scenario", "method", *params, "status", "objective_J", "gap_pct", "solve_time_s"]
    show = df[[c for c in cols if c in df.columns]].copy()
    if "objective_J" in show:
        show["objective_J"] = show["objective_J"] / 3.6e6
        show = show.rename(columns={"objective_J": "objective_kWh"})
    print(show.to_string(index=False, max_rows=80, float_format=lambda v: f"{v:.4g}"))
    failed = int((df["error"] != "").sum())
    print(f"{len(df)} cells in {args.out}, {failed} failed" + (
        " (their errors are in the 'error' column; --retry-failed runs them again)"
        if failed else ""))  # fmt: skip
    return 0


def _check_output(path, flag: str) -> None:
    """Before the run, without writing anything: an output file must be writable once the run
    is done, its missing folders made then (the nearest existing folder above it must be a
    writable folder), so that a long run never ends in a failed write and a refused input
    leaves nothing behind."""
    if not path:
        return
    p = Path(path)
    if p.is_dir():
        raise InvalidParameterError(f"{flag}: '{path}' is a folder; give a file name")
    up = p.parent
    while not up.exists() and up != up.parent:
        up = up.parent
    if not up.is_dir():
        raise InvalidParameterError(
            f"{flag}: cannot make the folder '{p.parent}' ('{up}' is a file, not a folder)"
        )
    try:  # an unnamed temporary file (O_TMPFILE on Linux): nothing visible is written
        with tempfile.TemporaryFile(dir=up):
            pass
    except OSError as exc:
        raise InvalidParameterError(
            f"{flag}: cannot write into '{up}' ({exc.strerror or exc})"
        ) from None
    if flag == "--plot":
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.figure import Figure

        kinds = Figure().canvas.get_supported_filetypes()
        if p.suffix.lower().lstrip(".") not in kinds:
            raise InvalidParameterError(
                f"--plot: '{path}' has no figure format matplotlib writes; end it in one of "
                f"{', '.join('.' + k for k in sorted(kinds))}"
            )


def _make_folder(path) -> Path:
    """After the run: the output's missing folders (checked writable by _check_output)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def _progress(i, n, name, result):
    """One line per finished method on stderr (a comparison of every method takes a while)."""
    print(f"  [{i}/{n}] {name:<32} {result.status:<18} {result.solve_time_s:8.2f} s",
          file=sys.stderr, flush=True)  # fmt: skip


def _grid_points(text: str):
    """--grid-bound's value: "auto" or an integer (checked where it is used)."""
    text = text.strip()
    if text.lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: valid is 'auto', 0 or an integer 3 to 100001"
        ) from None


def _dask_arguments(p, unit: str) -> None:
    """The options of a table run on Dask (sweep, family): cluster, threads, retry, bound."""
    p.add_argument("--workers", type=int, default=2, help="local cluster processes (default 2)")
    p.add_argument("--threads", type=int, default=1, help=f"numba threads per {unit} (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")  # fmt: skip
    p.add_argument("--retry-failed", action="store_true", help=f"run failed {unit}s again")
    p.add_argument("--no-bound", action="store_true",
                   help="skip the convex bound (no gap_pct)")  # fmt: skip


class _OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors in one line (``emsopt solve: error: ...``), exit 2, like
    every other user mistake; ``--help`` still prints the whole usage."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {' '.join(message.split())} "
                         f"(see '{self.prog} --help')\n")  # fmt: skip
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    from .scenario import DEFAULT_SCENARIO

    parser = _OneLineParser(
        prog="emsopt",
        description="Energy management of battery + supercapacitor vehicles: compare methods "
        "on one route model and one plant.",
    )
    parser.add_argument("--version", action="version", version=f"emsopt {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_OneLineParser)
    sub.add_parser("scenarios", help="list the bundled scenarios").set_defaults(func=cmd_scenarios)
    sub.add_parser("methods", help="list the registered methods and their options").set_defaults(
        func=cmd_methods
    )

    def scenario_args(p, example="soc_batt_initial=0.6"):
        p.add_argument(
            "--scenario",
            default=DEFAULT_SCENARIO,
            help=f"bundled scenario name or TOML path (default {DEFAULT_SCENARIO})",
        )
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help=f"override a scenario value, e.g. --set {example}",
        )

    def common(p):
        scenario_args(p)
        p.add_argument("--option", action="append", metavar="METHOD.KEY=VALUE",
                       help="a method's option, e.g. --option dp.grid_points=1001")  # fmt: skip

    ps = sub.add_parser("solve", help="run one method and print its result")
    common(ps)
    ps.add_argument("--method", required=True, help="a registered method (see 'emsopt methods')")
    ps.add_argument("--json", help="write the metrics as JSON")
    ps.add_argument("--csv", help="write the per-stage trajectories as CSV")
    ps.add_argument("--plot", help="write the figure as PNG")
    ps.set_defaults(func=cmd_solve)

    pc = sub.add_parser("compare", help="run several methods on one scenario and tabulate")
    common(pc)
    pc.add_argument("--methods", help="comma-separated method names (default: all)")
    pc.add_argument("--out", help="folder for comparison.csv, comparison.json, comparison.png")
    pc.add_argument("--json", help="write the JSON list of results here")
    pc.add_argument("--report", metavar="FILE.html",
                    help="write a self-contained HTML report (scenario, table, figures)")  # fmt: skip
    pc.add_argument("--sweep", action="append", metavar="KEY=V1,V2,...",
                    help="run the comparison for each value of a scenario key or a METHOD.OPTION, "
                    "e.g. --sweep soc_batt_initial=1.0,0.8,0.6,0.4,0.3")  # fmt: skip
    pc.add_argument("--layout", choices=("table", "thesis"), default="table",
                    help="table: one row per method; thesis: the rows of thesis tables 3.3 to 3.5 "
                    "per method, one column per swept value")  # fmt: skip
    pc.set_defaults(func=cmd_compare)

    pp = sub.add_parser("pareto", help="energy against battery wear: methods at several wear "
                        "weights, with the certified frontier")  # fmt: skip
    common(pp)
    pp.add_argument("--methods", help="comma-separated methods run at every weight (default "
                    "dp,aecms,convex)")  # fmt: skip
    pp.add_argument("--baselines", help="comma-separated methods run once, drawn as points "
                    "(default battery_only_no_regen,battery_only,moving_average; '' for none)")  # fmt: skip
    pp.add_argument("--weights", help="wear weights [J per %% of capacity], or multiples of the "
                    "economic weight such as 10x (default 0,1x,3x,10x,30x,100x)")  # fmt: skip
    pp.add_argument("--plain-bound", action="store_true",
                    help="the bound of the relaxation alone at each weight (faster on long "
                    "routes, looser, still certified)")  # fmt: skip
    pp.add_argument("--grid-bound", type=_grid_points, default=0, metavar="POINTS",
                    help="the bound at each weight is the larger of the convex one and the grid "
                    "bound on this many SC energy points (e.g. 801 or auto; sees the wear's "
                    "nonconvexity; default 0: the convex bound alone)")  # fmt: skip
    pp.add_argument("--csv", help="write the points (and the bound at each weight) as CSV")
    pp.add_argument("--plot", help="write the figure (PNG, SVG, PDF)")
    pp.add_argument("--report", metavar="FILE.html", help="write a self-contained HTML report")
    pp.set_defaults(func=cmd_pareto)

    pb = sub.add_parser("bound", help="the certified lower bound of a scenario: monolithic, or "
                        "by blocks on Dask for long routes")  # fmt: skip
    scenario_args(pb, "route.laps=70")
    pb.add_argument("--plain", action="store_true",
                    help="the relaxation alone (faster, looser, still certified)")  # fmt: skip
    pb.add_argument("--blocks", type=int, metavar="N",
                    help="the bound by blocks of at most N stages, their SC energy priced at "
                    "the cuts (formulations/convex.md 3b), run on Dask")  # fmt: skip
    pb.add_argument("--overlap", type=int, metavar="N",
                    help="stages beyond each block of the programs that price its cuts "
                    "(default 200)")  # fmt: skip
    pb.add_argument("--workers", type=int, default=2, help="local cluster processes (default 2)")
    pb.add_argument("--scheduler", metavar="ADDRESS",
                    help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")  # fmt: skip
    pb.add_argument("--json", help="write the bound and how it was made as JSON")
    pb.set_defaults(func=cmd_bound)

    pz = sub.add_parser("size", help="size the SC bank's strings in parallel (and the "
                        "battery's) with the energy management: one convex program, checked "
                        "by dp")  # fmt: skip
    scenario_args(pz)
    pz.add_argument("--strings", default="1:8", metavar="LOW:HIGH",
                    help="the range of strings in parallel (default 1:8)")  # fmt: skip
    pz.add_argument("--battery-strings", dest="battery_strings", metavar="LOW:HIGH",
                    help="size the battery's strings in parallel too, over this range (each "
                    "string keeps its cells' current limits; default: the scenario's battery)")  # fmt: skip
    pz.add_argument("--battery-price", dest="battery_price_eur_per_kwh", type=float,
                    help="price of the battery [EUR/kWh of nominal energy] (default 150): a "
                    "string's price with --battery-strings, the wear's with --battery-wear")  # fmt: skip
    pz.add_argument("--battery-wear", dest="battery_wear", action="store_true",
                    help="price the battery's wear at the sizing's prices (the pack's price per "
                    "kWh against the energy's; default: the scenario's wear weight)")  # fmt: skip
    pz.add_argument("--trips", type=float, help="trips of the route over the vehicle's life "
                    "(default: --life-km over the route's length)")  # fmt: skip
    pz.add_argument("--life-km", dest="life_km", type=float,
                    help="the vehicle's life [km] (default 720000)")  # fmt: skip
    pz.add_argument("--energy-price", dest="energy_price_eur_per_kwh", type=float,
                    help="price of the energy [EUR/kWh] (default 0.25)")  # fmt: skip
    pz.add_argument("--cell-price", dest="cell_price_eur", type=float,
                    help="price of one SC cell [EUR] (default 45)")  # fmt: skip
    pz.add_argument("--dp", default="neighbours", choices=("neighbours", "range", "none"),
                    help="where dp checks: the optimum's integer neighbours (default), every "
                    "size of the range, or none")  # fmt: skip
    pz.add_argument("--no-curve", action="store_true",
                    help="the certified bound only at the sizes dp runs, not at every size")  # fmt: skip
    pz.add_argument("--workers", type=int, default=1,
                    help="dp's runs on a local Dask cluster of this many processes (default 1: "
                    "here, one after another)")  # fmt: skip
    pz.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler")
    pz.add_argument("--csv", help="write the table (one row per size) as CSV")
    pz.add_argument("--plot", help="write the figure (PNG, SVG, PDF)")
    pz.set_defaults(func=cmd_size)

    pw = sub.add_parser("sweep", help="run a grid of scenarios x methods x parameters on Dask")
    pw.add_argument("--scenarios", default="bus-vecto-urban",
                    help="comma-separated scenario names or .toml paths")  # fmt: skip
    pw.add_argument("--methods", required=True, help="comma-separated method names")
    pw.add_argument("--param", action="append", metavar="KEY=V1,V2,...",
                    help="a swept scenario key (e.g. sc_cells_parallel=1,2,3) or METHOD.OPTION "
                    "(e.g. mpc.horizon=10,30,100); repeat for a grid")  # fmt: skip
    pw.add_argument("--option", action="append", metavar="METHOD.KEY=VALUE",
                    help="a method option held fixed in every cell")  # fmt: skip
    pw.add_argument("--out", required=True, metavar="FILE.csv",
                    help="the table, one row per cell, appended as cells finish; a rerun skips "
                    "the cells already in it")  # fmt: skip
    _dask_arguments(pw, "cell")
    pw.set_defaults(func=cmd_sweep)

    pf = sub.add_parser("family", help="run methods on the seeded problem family on Dask, with "
                        "gap statistics against the certified bound")  # fmt: skip
    pf.add_argument("--seeds", default="0:40",
                    help="seeds: a range (0:200, end excluded), a list (3,7,11) or both "
                    "(default 0:40)")  # fmt: skip
    pf.add_argument("--kind", default="mixed", help="mixed (default), bus or car")
    pf.add_argument(
        "--methods",
        default="battery_only,dp,ecms,nlp,convex",
        help="comma-separated method names (default battery_only,dp,ecms,nlp,convex)",
    )
    pf.add_argument("--option", action="append", metavar="METHOD.KEY=VALUE",
                    help="a method option held fixed in every row")  # fmt: skip
    pf.add_argument("--out", default="family.csv", metavar="FILE.csv",
                    help="the table, one row per seed and method; a rerun skips the rows already "
                    "in it (default family.csv)")  # fmt: skip
    pf.add_argument("--grid-bound", type=_grid_points, default=None, metavar="POINTS",
                    help="the bound is the larger of the convex one and the grid bound on this "
                    "many SC energy points (default auto: as many as its budget of cell pairs "
                    "allows; 0: the convex bound alone)")  # fmt: skip
    _dask_arguments(pf, "row")
    pf.set_defaults(func=cmd_family)
    return parser


def _printable(text: str, limit: int = 2000) -> str:
    """One line for a terminal: control characters (an ANSI escape in a name) shown as '?',
    at most ``limit`` characters."""
    text = "".join(c if c.isprintable() else "?" for c in text)
    return text if len(text) <= limit else text[: limit - 20] + " ... (cut)"


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except EmsoptError as exc:
        print(f"emsopt: error: {_printable(' '.join(str(exc).split()))}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"emsopt: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)  # fmt: skip
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
