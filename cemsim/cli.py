"""The ``cemsim`` command line.

Every command prints a table in the report's units, or JSON with ``--json``. Bad input (files, keys,
arguments, non-physical values, ill-posed models) gives a one-line message on stderr naming the file,
key or item, and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

from cemsim.errors import CemsimError, check_writable, naming

__all__ = ["main"]

IN = 0.0254
LBF = 4.4482216152605


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse exits with 2 as well; keep its usage line
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, not {text}")
    return value


def _seed(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"a random seed must be an integer >= 0, not {text}")
    return value


def _nonnegative_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, not {text}")
    return value


def _add_model(p):
    p.add_argument("--model", default=None, metavar="PATH_OR_NAME",
                   help="model file, or the name of a model in models/ (default: cem_phase2)")


def _add_workers(p):
    p.add_argument("--workers", type=int, default=0, metavar="N",
                   help="evaluate on a local dask.distributed cluster of N worker processes (default 0: serial)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="evaluate on a running dask.distributed scheduler (e.g. tcp://host:8786)")


def _check_workers(args):
    if args.workers < 0:
        raise CemsimError(f"--workers must be >= 0, got {args.workers}")
    if args.workers and args.scheduler:
        raise CemsimError("give --workers (a local cluster) or --scheduler (a running one), not both")


@contextlib.contextmanager
def _dask_client(args):
    """The dask.distributed client of ``--workers`` / ``--scheduler`` (None: serial), closed on exit."""
    client = cluster = None
    try:
        if args.workers or args.scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise CemsimError("--workers/--scheduler need dask.distributed: pip install 'cemsim[scale]'") from None
            if args.scheduler:
                try:
                    client = Client(args.scheduler, timeout=10)
                except (OSError, ValueError, TimeoutError) as exc:
                    raise CemsimError(f"--scheduler {args.scheduler}: cannot connect to a dask scheduler there "
                                      f"({exc})") from None
            else:
                from cemsim.parallel import local_cluster

                cluster = local_cluster(args.workers)
                client = Client(cluster)
        yield client
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _build_parser():
    parser = _Parser(prog="cemsim", description="Simulator of NASA Langley's CSI Evolutionary Model (CEM).")
    from cemsim import __version__

    parser.add_argument("--version", action="version", version=f"cemsim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("modes", help="mode table (index, Hz, description) beside the report's values")
    _add_model(p)
    p.add_argument("--fmax", type=_positive_float, default=30.0, metavar="HZ", help="highest frequency (Hz)")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("elements", help="member table: id, group, bay, type, length, stiffness, static force")
    _add_model(p)
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("reproduce", help="run the study and write the reproduction report")
    p.add_argument("--out", default="reproduction", metavar="DIR", help="output folder (default: reproduction)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")

    p = sub.add_parser("calibrate", help="tune the model's declared parameters to the report's FEM modes")
    _add_model(p)
    p.add_argument("--write", action="store_true", help="write the tuned values back into the model file")
    p.add_argument("--max-evaluations", type=int, default=400, metavar="N", help="optimizer budget")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("dampers", help="damper properties by the design equations beside report Tables 4.10 and 4.12")
    p.add_argument("--temperature", type=float, default=70.0, metavar="F",
                   help="VEM temperature of the design equations (deg F, default 70; valid 70-79.5)")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("mse", help="banded modal strain energy damping (Table 4.13) with the exact complex check")
    _add_model(p)
    p.add_argument("--layout", default="phase2_60", metavar="NAME_OR_PATH",
                   help="damper layout in dampers/layouts/ or a file (default: phase2_60, Table 4.9)")
    p.add_argument("--properties", choices=["design", "predicted", "measured"], default="measured",
                   help="damper properties: the design equations, Table 4.10 or Table 4.12 (default)")
    p.add_argument("--temperature", type=float, default=None, metavar="F",
                   help="VEM temperature for --properties design (deg F, default 70)")
    p.add_argument("--groups", default=None, metavar="MODE,...",
                   help="also print the group and bay strain-energy shares of these system modes")
    p.add_argument("--no-exact", action="store_true", help="skip the exact complex-mode check")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("crosscheck", help="reduced modal model against the full structural model")
    _add_model(p)
    p.add_argument("--frequency", action="store_true", required=True,
                   help="frequency-domain check (the only one so far): direct sparse solves vs modal sums")
    p.add_argument("--damped", default="phase2_60", metavar="LAYOUT",
                   help="damper layout for the damped check (default phase2_60); 'none' skips it")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("plant", help="modal state-space plant summary (states, signals, modes, sample rate)")
    _add_model(p)
    p.add_argument("--damped", default=None, metavar="LAYOUT",
                   help="damped plant: banded MSE modes of this damper layout (e.g. phase2_60)")
    p.add_argument("--ids", action="store_true",
                   help="apply the identified frequencies/damping (Table 2.1, or Table 2.3 with --damped)")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("openloop", help="predicted open-loop RMS LOS for random thruster disturbances (Table 3.1)")
    _add_model(p)
    p.add_argument("--damped", default=None, metavar="LAYOUT", help="also the passively damped plant (Table 4.17)")
    p.add_argument("--intensity", type=_positive_float, default=None, metavar="W",
                   help="white-noise intensity at the 1-10 Hz filter input (V^2 s); default: calibrated so that "
                        "the undamped OSS #1 x LOS is 167.3 arc-sec")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("design", help="synthesize a controller and report its requirements (§3.1.2, Tables 3.2, 3.7)")
    p.add_argument("controller", metavar="NAME_OR_PATH",
                   help="controller spec in models/controllers/ (h2-a1.4 or h2_a1_4) or a .toml file")
    _add_model(p)
    p.add_argument("--save", default=None, metavar="PATH",
                   help="write the controller (discrete and continuous, signal names, design plant) to this .npz "
                        "file, for `cemsim simulate PATH`")
    p.add_argument("--auto-tune", action="store_true",
                   help="H2 only: scale the weight groups z_los, z_u, w_y to minimize J_p (eq. 3.2) subject to "
                        "stability, sigma_min >= 0.5 and roll-off >= 10 dB; report hand- vs auto-tuned")
    p.add_argument("--tuned", action="store_true",
                   help="H2 only: the weight factors shipped in the file's [tuned] table (found by --auto-tune on "
                        "cem_phase2) instead of the report's weights as printed")
    p.add_argument("--max-evaluations", type=int, default=None, metavar="N",
                   help="syntheses allowed to --auto-tune (default 60, about 1 s each)")
    p.add_argument("--optimize-gains", action="store_true",
                   help="LVF only: redesign the gains (SANDY-like, §3.4.4) before the requirements report")
    p.add_argument("--var-limit", type=_positive_float, default=None, metavar="V2",
                   help="thruster command variance limit for --optimize-gains (V^2, default 0.5)")
    p.add_argument("--save-spec", default=None, metavar="PATH",
                   help="with --optimize-gains: write the designed LVF specification (.toml)")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("simulate", help="time-domain tests of a controller on the reduced modal model at 350 Hz "
                                        "(random, dwell, decay, frf/ERA, cpot)")
    p.add_argument("controller", metavar="NPZ_OR_NAME",
                   help="a controller saved by `cemsim design NAME --save FILE.npz`, or a controller spec to design")
    p.add_argument("--test", choices=["random", "dwell", "decay", "frf", "cpot"], default="random",
                   help="random: 1-10 Hz random thruster test, RMS beside the covariance (Tables 3.2-3.6); dwell: "
                        "sines with the loop open, loop closed at 10 s (Fig. 3.14); decay: free decay identified by "
                        "ERA; frf: closed-loop FRF identified by ERA (Table 3.7); cpot: loop gain raised until the "
                        "response diverges (§3.5)")
    _add_model(p)
    p.add_argument("--duration", type=_positive_float, default=None, metavar="S",
                   help="record length (s; default random 120, dwell 20, decay 20, frf 600, cpot 40)")
    p.add_argument("--seed", type=_seed, default=1, metavar="N", help="random generator seed (default 1)")
    p.add_argument("--gain", type=_nonnegative_float, default=1.0, metavar="K",
                   help="loop gain multiplier, CPOT (default 1; 0 is the open loop)")
    p.add_argument("--delay", choices=["sample", "pade"], default="sample",
                   help="computational delay: an exact one-sample delay (default) or the analysis' Pade filter")
    p.add_argument("--plot", default=None, metavar="FILE", help="dwell: write the LOS histories to this image")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("whatif", help="damper what-if studies: added damping and open-loop LOS per case "
                                      "(banded MSE), serial or on a dask cluster")
    p.add_argument("study", choices=["temperature", "loss", "groups"],
                   help="temperature: design-equation properties at --values deg F (default 70,72.5,75,77.5,79.5); "
                        "loss: measured loss factors scaled by --values (default 0.5,1,1.5,2); groups: the layout, "
                        "then without each damper group in turn")
    _add_model(p)
    p.add_argument("--layout", default="phase2_60", metavar="NAME_OR_PATH", help="damper layout (default phase2_60)")
    p.add_argument("--values", default=None, metavar="V,...", help="temperatures (deg F) or loss-factor scales")
    _add_workers(p)
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("sensitivity", help="how the report comparisons move with each tuned model parameter: "
                                           "Table 2.1 frequencies, Table 3.1 LOS ratios, and an H2 controller "
                                           "re-synthesized on every model (its RMS LOS reductions)")
    _add_model(p)
    p.add_argument("--parameters", default=None, metavar="NAME,...",
                   help="parameters of the model file (default: every one declared with bounds, i.e. tuned)")
    p.add_argument("--step", type=float, default=0.1, metavar="S",
                   help="relative step: each parameter at (1-S) and (1+S) times its value, clipped to its bounds "
                        "(default 0.1)")
    p.add_argument("--controller", default="h2-a1.4", metavar="NAME_OR_PATH",
                   help="H2 specification re-synthesized on every model (default h2-a1.4, printed weights)")
    p.add_argument("--plot", default=None, metavar="FILE", help="write a tornado chart of the y reduction")
    _add_workers(p)
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("view", help="3D views: animated mode shapes (offline HTML page, meshcat) or the model "
                                    "mesh (GLB)")
    p.add_argument("what", choices=["modes", "model"],
                   help="modes: mode shapes animated in a self-contained HTML page (.html) or the modes at their "
                        "peak as meshes (.glb); model: the model as a tube mesh (.glb)")
    _add_model(p)
    p.add_argument("--modes", default=None, metavar="N,N,...",
                   help="mode numbers as `cemsim modes` lists them (default 7,8,9: the first elastic modes)")
    p.add_argument("--out", default=None, metavar="FILE", help="output .html or .glb (default modes.html / model.glb)")
    p.add_argument("--scale", type=_positive_float, default=None, metavar="X",
                   help="factor on the mass-normalized shapes, m sqrt(kg) (default: peak 8 %% of the model length)")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="frames per cycle, a multiple of 4 (24)")
    p.add_argument("--fmax", type=_positive_float, default=None, metavar="HZ",
                   help="modes solved up to this frequency (Hz; default 30)")
    p.add_argument("--cables", action="store_true", help="also draw the suspension cables")

    p = sub.add_parser("record", help="record a random test of a controller (350 Hz digital loop) to an MCAP file "
                                      "for Foxglove")
    p.add_argument("controller", metavar="NPZ_OR_NAME",
                   help="a controller saved by `cemsim design NAME --save FILE.npz`, or a controller spec to design")
    _add_model(p)
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="the recording to write (.mcap)")
    p.add_argument("--duration", type=_positive_float, default=20.0, metavar="S",
                   help="record length after 20 s of settling (s; default 20)")
    p.add_argument("--seed", type=_seed, default=1, metavar="N", help="random generator seed (default 1)")
    p.add_argument("--scene-rate", type=_nonnegative_float, default=30.0, metavar="HZ",
                   help="rate of the deformed-truss channel /cem/truss (Hz; default 30, 0 leaves it out)")
    p.add_argument("--magnification", type=_positive_float, default=None, metavar="X",
                   help="factor on the truss displacements drawn (default: peak 5 %% of the model length)")

    p = sub.add_parser("plot", help="pictures (matplotlib): the model, plant frequency responses, singular values")
    p.add_argument("what", choices=["model", "frf", "sigma"],
                   help="model: 3D wireframe; frf: Bode plots of output/input pairs; sigma: singular values of "
                        "thrusters -> LOS and thrusters -> accelerometers")
    _add_model(p)
    p.add_argument("--out", default=None, metavar="FILE", help="output image (default: WHAT.png)")
    p.add_argument("--damped", default=None, metavar="LAYOUT",
                   help="frf/sigma: overlay the passively damped plant of this damper layout (e.g. phase2_60)")
    p.add_argument("--ids", action="store_true", help="frf/sigma: identified frequencies/damping (Tables 2.1/2.3)")
    p.add_argument("--pairs", default=None, metavar="OUT:IN,...",
                   help="frf: output:input pairs, e.g. accel_3:thruster_3,oss1_x:thruster_1")
    p.add_argument("--fmin", type=_positive_float, default=None, metavar="HZ", help="frf/sigma: lowest Hz (0.05)")
    p.add_argument("--fmax", type=_positive_float, default=None, metavar="HZ", help="frf/sigma: highest Hz (30)")
    return parser


def _modes(args):
    from cemsim.modal import solve_modes
    from cemsim.reference import match_modes, reference_modes
    from cemsim.structure import build_structure, load_model

    definition = load_model(args.model)
    structure = build_structure(definition)
    modes = solve_modes(structure, fmax=args.fmax)
    table = modes.table()
    matches = match_modes(table, reference_modes(definition))
    by_mode = {m.matched_index: m for m in matches if m.matched_index is not None}
    if args.json:
        out = {"model": definition.name, "fmax_hz": args.fmax, "modes": []}
        for row in table:
            entry = dict(row)
            m = by_mode.get(row["index"])
            if m is not None:
                entry["report"] = {"index": m.index, "description": m.description, "freq_hz": m.freq_hz,
                                   "error_pct": m.error_pct, "matched_by_name": m.by_name}
            out["modes"].append(entry)
        print(json.dumps(out, indent=2))
        return 0
    print(f"Model {definition.name}: {len(table)} modes below {args.fmax:g} Hz "
          f"({structure.ndof} DOF, mass {structure.total_mass() / 0.45359237:.1f} lb)")
    print(f"{'mode':>4}  {'freq (Hz)':>10}  {'description':<44} {'report':>30}  {'Hz':>7}  {'error':>7}")
    for row in table:
        m = by_mode.get(row["index"])
        rep = "" if m is None else f"{m.index:>3} {m.description[:25]:<26}  {m.freq_hz:7.3f}  {m.error_pct:+6.1f}%"
        print(f"{row['index']:>4}  {row['freq_hz']:10.4f}  {row['description']:<44} {rep}")
    missing = [m for m in matches if m.matched_index is None]
    for m in missing:
        print(f"   report mode {m.index} ({m.description}, {m.freq_hz} Hz): no match", file=sys.stderr)
    return 0


def _elements(args):
    from cemsim.structure import build_structure

    structure = build_structure(args.model)
    rows = structure.member_table()
    if args.json:
        out = {"model": structure.name, "members": [
            {"id": r["id"], "group": r["group"], "bay": r["bay"], "type": r["type"], "class": r["class"],
             "nodes": r["nodes"], "length_in": r["length"] / IN, "stiffness_lb_in": r["stiffness"] / (LBF / IN),
             "static_force_lb": r["static_force"] / LBF} for r in rows]}
        print(json.dumps(out, indent=2))
        return 0
    print(f"{'id':>5}  {'group':<44} {'bay':>4} {'type':<16} {'length (in)':>11} {'k (lb/in)':>11} "
          f"{'static (lb)':>11}")
    for r in rows:
        bay = "" if r["bay"] is None else r["bay"]
        print(f"{r['id']:>5}  {r['group'][:44]:<44} {bay:>4} {r['type']:<16} {r['length'] / IN:11.3f} "
              f"{r['stiffness'] / (LBF / IN):11.1f} {r['static_force'] / LBF:11.3f}")
    return 0


def _reproduce(args):
    from cemsim.reproduce import reproduce

    result = reproduce(args.out, progress=not args.json)
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def _calibrate(args):
    from cemsim.calibrate import calibrate

    result = calibrate(args.model, write=args.write, max_evaluations=args.max_evaluations,
                       progress=not args.json)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(result.summary())
    return 0


def _dampers(args):
    from cemsim.damping.design import compare_with_tables

    table = compare_with_tables(args.temperature)
    lb_in = LBF / IN

    def pair(value):
        return None if value is None else {"k_lb_in": value[0] / lb_in, "eta": value[1]}

    if args.json:
        out = {"temperature_F": args.temperature, "types": {
            name: {"bands": [{"band": r["band"], "ref_hz": r["ref_hz"], "lo_hz": r["lo_hz"], "hi_hz": r["hi_hz"],
                              "design": pair(r["design"]), "predicted": pair(r["predicted"]),
                              "measured": pair(r["measured"])} for r in rows]}
            for name, rows in table.items()}}
        print(json.dumps(out, indent=2))
        return 0

    def columns(value, design):
        if value is None:
            return f"{'-':>8} {'-':>6} {'-':>7} {'-':>9}"
        return (f"{value[0] / lb_in / 1e3:8.1f} {value[1]:6.3f} {design[0] / value[0]:7.3f} "
                f"{design[1] / value[1]:9.3f}")

    print(f"Damper properties by the design equations (eqs. 4.20-4.44) at {args.temperature:g} deg F, beside "
          f"report Table 4.10 (predicted, 70 deg F) and Table 4.12 (measured, 75 deg F); k in kip/in, "
          f"ratios design/table")
    for name, rows in table.items():
        print(f"\n{name}")
        print(f"{'band':>4} {'ref Hz':>6} {'band Hz':<9}  {'design k':>8} {'eta':>6}  {'T4.10 k':>8} {'eta':>6} "
              f"{'k ratio':>7} {'eta ratio':>9}  {'T4.12 k':>8} {'eta':>6} {'k ratio':>7} {'eta ratio':>9}")
        for r in rows:
            design = r["design"]
            print(f"{r['band']:>4} {r['ref_hz']:6.1f} {r['lo_hz']:4.1f}-{r['hi_hz']:<4.1f}  "
                  f"{design[0] / lb_in / 1e3:8.1f} {design[1]:6.3f}  {columns(r['predicted'], design)}  "
                  f"{columns(r['measured'], design)}")
    return 0


def _pairs(text):
    pairs = []
    for item in text.split(","):
        parts = [x.strip() for x in item.split(":")]
        if len(parts) != 2 or not all(parts):
            raise CemsimError(f"--pairs takes output:input pairs separated by commas (e.g. accel_3:thruster_3), "
                              f"not {item!r}")
        pairs.append(tuple(parts))
    return pairs


def _plot(args):
    from cemsim.viz.plots import check_image_path

    out = args.out or f"{args.what}.png"
    check_image_path(out)  # before the (slow) model
    if args.what == "model":
        given = [o for o, v in (("--damped", args.damped), ("--ids", args.ids or None), ("--pairs", args.pairs),
                                ("--fmin", args.fmin), ("--fmax", args.fmax)) if v is not None]
        if given:
            raise CemsimError(f"{', '.join(given)}: for 'plot frf' and 'plot sigma', not 'plot model'")
        from cemsim.viz.plots import plot_model

        path = plot_model(args.model, out)
        print(f"wrote {path}")
        return 0
    args.fmin = 0.05 if args.fmin is None else args.fmin
    args.fmax = 30.0 if args.fmax is None else args.fmax
    if args.fmin >= args.fmax:
        raise CemsimError(f"--fmin ({args.fmin:g} Hz) must be below --fmax ({args.fmax:g} Hz)")
    if args.pairs is not None and args.what != "frf":
        raise CemsimError("--pairs is for 'plot frf'")
    pairs = _pairs(args.pairs) if args.pairs is not None else None
    from cemsim.modal import solve_modes
    from cemsim.plant import damped_plant, plant_from_modes
    from cemsim.structure import build_structure
    from cemsim.viz.plots import DEFAULT_PAIRS, plot_frf, plot_sigma

    structure = build_structure(args.model)
    modes = solve_modes(structure)
    plants = {"undamped" + (" (Table 2.1 ID)" if args.ids else ""): plant_from_modes(modes, identified=args.ids)}
    if args.damped is not None:
        plants[f"damped {args.damped}" + (" (Table 2.3 ID)" if args.ids else "")] = damped_plant(
            structure, args.damped, identified=args.ids, undamped_modes=modes)
    if pairs:
        first = next(iter(plants.values()))
        first.output_index([o for o, _ in pairs])  # unknown names: a SignalError naming them
        first.input_index([i for _, i in pairs])
    if args.what == "frf":
        path = plot_frf(plants, out, pairs or DEFAULT_PAIRS, (args.fmin, args.fmax))
    else:
        path = plot_sigma(plants, out, (args.fmin, args.fmax))
    print(f"wrote {path}")
    return 0


def _mse_modes(args):
    parts = []
    if args.groups is None:
        return parts
    for text in _comma_items(args.groups, "--groups", "system mode numbers", "10,11"):
        if not text.isdigit() or int(text) < 1:
            raise CemsimError(f"--groups takes system mode numbers separated by commas, not {args.groups!r}")
        parts.append(int(text))
    return parts


def _mse(args):
    from cemsim.damping.study import mse_study

    study = mse_study(model=args.model, layout=args.layout, properties=args.properties,
                      temperature_F=args.temperature, exact=not args.no_exact, groups=_mse_modes(args))
    if args.json:
        print(json.dumps(study, indent=2))
        return 0
    print(f"MSE damping prediction: model {study['model']}, layout {study['layout']} ({study['dampers']} dampers), "
          f"properties {study['properties']}; report column: {study['report_source']}")
    print(f"{'mode':>4} {'band':>4} {'no':>3} {'freq (Hz)':>9}  {'added %':>8} {'exact %':>8}  {'report':>24}  "
          f"{'ratio':>6}  description")
    for m in study["modes"]:
        exact = "" if m["exact_damping_pct"] is None else f"{m['exact_damping_pct']:8.3f}"
        rep = m.get("report")
        rtxt = "" if rep is None else f"{rep['index']:>3} {rep['freq_hz']:7.3f} Hz {rep['added_damping_pct']:6.2f} %"
        ratio = ("" if not rep or not rep["added_damping_pct"]
                 else f"{m['added_damping_pct'] / rep['added_damping_pct']:6.2f}")
        print(f"{m['index']:>4} {m['band']:>4} {m['number']:>3} {m['freq_hz']:9.4f}  {m['added_damping_pct']:8.3f} "
              f"{exact:>8}  {rtxt:>24}  {ratio:>6}  {m['description']}")
    for mode, shares in study.get("groups", {}).items():
        print(f"\nsystem mode {mode}: percent elastic strain energy by group (largest first); geometric strain "
              f"energy (cable and strut preload) {shares['geometric_pct']:.2f} % of the total")
        for group, pct in list(shares["groups"].items())[:12]:
            print(f"  {group:<50} {pct:7.2f}")
        print("  by bay:")
        for key, pct in list(shares["bays"].items())[:12]:
            print(f"  {key:<50} {pct:7.2f}")
    return 0


def _crosscheck(args):
    from cemsim.crosscheck import frequency_crosscheck
    from cemsim.structure import build_structure

    structure = build_structure(args.model)
    results = {"undamped": frequency_crosscheck(structure)}
    if args.damped.lower() != "none":
        results["damped"] = frequency_crosscheck(structure, layout=args.damped)
        results["damped_real_modes_mse"] = frequency_crosscheck(structure, layout=args.damped, complex_modes=False)
    if args.json:
        print(json.dumps({k: r.as_dict() for k, r in results.items()}, indent=2))
        return 0
    labels = {"undamped": "undamped (uniform loss factor 0.002 in both models)",
              "damped": f"damped, {args.damped}: complex modes of the damped structure",
              "damped_real_modes_mse": f"damped, {args.damped}: real modes with MSE damping (the report's plant)"}
    for key, r in results.items():
        print(f"\n{labels[key]}: peak of sigma_max near each mode below 10 Hz, modal (modes < 30 Hz) vs direct "
              "(SI: m/s^2 per N, rad per N)")
        print(f"{'mode':>4} {'Hz':>7}  {'outputs':<15} {'direct':>11} {'modal':>11} {'error':>8}")
        for p in r.peaks:
            print(f"{p['mode']:>4} {p['freq_hz']:7.3f}  {p['outputs']:<15} {p['peak_direct']:11.4e} "
                  f"{p['peak_modal']:11.4e} {p['error_pct']:7.3f}%")
        if key == "damped_real_modes_mse":  # the report's approximation, measured against the exact damped model
            print(f"max peak error {r.max_peak_error_pct:.3f} % (not held to the 2 % acceptance: this is the error "
                  "of the real-mode + MSE approximation against the complex damped structure)")
        else:
            verdict = "ok" if r.max_peak_error_pct < 2.0 else "FAIL"
            print(f"max peak error {r.max_peak_error_pct:.3f} % (acceptance 2 %: {verdict})")
        print("convergence: relative residual over 0.05-10 Hz vs modes kept")
        for c in r.convergence:
            print(f"  {c['n_modes']:>3} modes (to {c['max_freq_hz']:6.2f} Hz): {c['relative_residual']:.3e}")
    return 0


def _plant(args):
    from cemsim.modal import solve_modes
    from cemsim.plant import damped_plant, plant_from_modes
    from cemsim.structure import build_structure

    structure = build_structure(args.model)
    if args.damped is not None:
        plant = damped_plant(structure, args.damped, identified=args.ids)
    else:
        plant = plant_from_modes(solve_modes(structure), identified=args.ids)
    summary = plant.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"Plant {summary['source']}: {summary['states']} states, {len(summary['inputs'])} inputs, "
          f"{len(summary['outputs'])} outputs, {len(summary['modes_kept'])} modes "
          f"({min(summary['freq_hz']):.3f}-{max(summary['freq_hz']):.2f} Hz), sample rate "
          f"{summary['sample_rate_hz']:g} Hz")
    print(f"  inputs:  {', '.join(summary['inputs'])} (V)")
    print(f"  outputs: {', '.join(summary['outputs'])} (SI: m/s^2, rad)")
    print(f"  thruster dynamics eq. 2.8, Bessel 100 Hz filter, 1-sample Pade delay: "
          f"{'yes' if summary['dynamics'] else 'no'}")
    if summary["overrides"]:
        print(f"  identified overrides ({len(summary['overrides'])}):")
        print(f"  {'mode':>4} {'report':>6} {'Hz from':>8} {'Hz':>8} {'zeta % from':>11} {'zeta %':>7}  description")
        for o in summary["overrides"]:
            rep = "-" if o["report_mode"] is None else o["report_mode"]
            print(f"  {o['mode']:>4} {rep:>6} {o['freq_hz_from']:8.4f} {o['freq_hz']:8.4f} "
                  f"{o['damping_pct_from']:11.3f} {o['damping_pct']:7.3f}  {o['description']}")
    return 0


def _openloop(args):
    from cemsim.openloop import KEYS, TABLE_3_1, TABLE_4_17, open_loop_rms
    from cemsim.structure import build_structure

    result = open_loop_rms(build_structure(args.model), damped=args.damped, intensity=args.intensity)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    how = result["calibration"] or "given"
    print(f"Open-loop RMS LOS (arc-sec), 1-10 Hz random thruster commands of equal intensity "
          f"W = {result['disturbance_intensity']:.4g} ({how})")
    if result["fitted_ratios"]:
        print(f"(the model was calibrated to Table 3.1's ratios of {', '.join(result['fitted_ratios'])} to oss1x: "
              "those undamped values are fitted, not predicted; the damped ones are predictions)")
    if result["damped"]:
        print("(damped: the MSE added damping on Table 2.1's identified inherent damping, the undamped basis)")
    head = f"{'output':<8} {'cemsim':>8} {'T3.1 pred':>10} {'ratio':>6} {'T3.1 meas':>10}"
    if result["damped"]:
        head += f"   {'damped':>8} {'T4.17 pred':>10} {'ratio':>6} {'T4.17 meas':>10} {'reduction':>9}"
    print(head)
    for k in KEYS:
        line = (f"{k:<8} {result['rms_arcsec'][k]:8.2f} {TABLE_3_1['predicted'][k]:10.2f} "
                f"{result['ratio_to_table_3_1'][k]:6.2f} {TABLE_3_1['measured'][k]:10.2f}")
        if result["damped"]:
            d = result["damped"]
            line += (f"   {d['rms_arcsec'][k]:8.2f} {TABLE_4_17['predicted_damped'][k]:10.2f} "
                     f"{d['ratio_to_table_4_17'][k]:6.2f} {TABLE_4_17['measured_damped'][k]:10.2f} "
                     f"{100 * d['reduction'][k]:8.1f}%")
        print(line)
    return 0


def _design(args):

    from cemsim.control import build_controller, controller_kind, load_spec
    from cemsim.control.evaluate import evaluate_controller
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    kind = controller_kind(args.controller)  # a bad file fails before the (slow) structure is built
    load_spec(args.controller)  # every key and value checked, before the structure too
    if args.auto_tune and kind != "h2":
        raise CemsimError(f"--auto-tune tunes the weights of an H2 specification; {args.controller} is {kind!r}")
    if args.tuned and kind != "h2":
        raise CemsimError(f"--tuned applies an H2 specification's tuned weights; {args.controller} is {kind!r}")
    if args.tuned and args.auto_tune:
        raise CemsimError("--tuned uses the shipped tuned weights, --auto-tune finds new ones: give one of them")
    if args.tuned:
        from cemsim.control.h2 import load_h2_spec

        tuned_spec = load_h2_spec(args.controller)
        tuned_spec.tuned()  # a file without [tuned] fails before the model is built
    if (args.optimize_gains or args.save_spec) and kind != "lvf":
        raise CemsimError(f"--optimize-gains/--save-spec design LVF gains; {args.controller} is {kind!r}")
    if args.save_spec and not args.optimize_gains:
        raise CemsimError("--save-spec writes the gains designed by --optimize-gains: give both")
    if args.var_limit is not None and not args.optimize_gains:
        raise CemsimError("--var-limit is the command variance limit of --optimize-gains: give both")
    args.var_limit = 0.5 if args.var_limit is None else args.var_limit
    if args.max_evaluations is not None and not args.auto_tune:
        raise CemsimError("--max-evaluations is the budget of --auto-tune: give both")
    args.max_evaluations = 60 if args.max_evaluations is None else args.max_evaluations
    if args.max_evaluations < 8:
        raise CemsimError(f"--max-evaluations must be at least 8, got {args.max_evaluations}")
    if args.save_spec:
        if Path(args.save_spec).suffix != ".toml":
            raise CemsimError(f"--save-spec writes a TOML specification: give a .toml path, not {args.save_spec}")
        check_writable(args.save_spec)
    if args.save:
        if Path(args.save).suffix != ".npz":
            raise CemsimError(f"--save writes the controller as .npz (simulate and record read it): give a .npz "
                              f"path, not {args.save}")
        check_writable(args.save)
    structure = build_structure(args.model)
    modes = solve_modes(structure)
    extra, text = {}, []
    if args.auto_tune:
        from cemsim.control.tune import auto_tune

        tuned = auto_tune(args.controller, modes, structure, max_evaluations=args.max_evaluations,
                          progress=not args.json)
        controller, result = tuned.controller, tuned.tuned_evaluation
        extra["auto_tune"] = {**tuned.as_dict(), "hand_tuned_requirements": tuned.hand_evaluation.requirements}
        text.append(tuned.summary())
    elif args.optimize_gains:
        from cemsim.control.lvf import lvf_controller
        from cemsim.control.lvf_design import design_lvf_spec, lvf_spec_toml

        design = design_lvf_spec(args.controller, modes, command_var_limit_v2=args.var_limit)
        controller = lvf_controller(design.spec)
        if args.save_spec:
            from cemsim.io.atomic import write_text

            write_text(args.save_spec, lvf_spec_toml(design.spec))
        extra["lvf_design"] = design.as_dict()
        text.append(design.summary())
        result = evaluate_controller(controller, structure, modes=modes)
    else:
        controller = build_controller(args.controller, modes, tuned=args.tuned)
        result = evaluate_controller(controller, structure, modes=modes)
        if args.tuned:
            spec = tuned_spec
            model = structure.definition.name
            extra["tuned"] = {"factors": spec.tuned_factors, "model": spec.tuned_model, "source": spec.tuned_source}
            text.append(f"Tuned weights of {spec.name} for {spec.tuned_model}: "
                        + ", ".join(f"{g} x{k:.4g}" for g, k in spec.tuned_factors.items())
                        + f" ({spec.tuned_source})"
                        + ("" if model == spec.tuned_model else
                           f"\nNOTE: they were tuned on {spec.tuned_model}, this run uses the model {model}"))
    if args.save:
        from cemsim.control.saved import save_controller

        save_controller(controller, args.save)
    if args.json:
        out = {**result.as_dict(), **extra}
        if args.save:
            out["saved"] = str(args.save)
        print(json.dumps(out, indent=2))
        return 0
    for block in text:
        print(block)
        print()
    print(result.summary())
    if args.save:
        print(f"wrote the discrete controller to {args.save}")
    if args.save_spec:
        print(f"wrote the designed LVF specification to {args.save_spec}")
    return 0


def _loop_setup(args):
    """The structure, its modes, the controller (``args.controller``: saved .npz or a spec), its evaluation plant
    and the calibrated disturbance intensity, for the time-domain commands; a bad controller file fails before the
    (slow) model is built."""
    from cemsim.control.evaluate import evaluation_plant
    from cemsim.control.saved import controller_from
    from cemsim.modal import solve_modes
    from cemsim.openloop import open_loop_rms
    from cemsim.structure import build_structure

    controller = controller_from(args.controller, modes=None)
    structure = build_structure(args.model)
    modes = solve_modes(structure)
    if controller is None:
        controller = controller_from(args.controller, modes=modes)
    try:
        plant = evaluation_plant(modes, controller.plant, controller.layout, controller.sample_rate_hz)
    except CemsimError as exc:  # e.g. a saved controller's damper layout: name the file it came from
        raise naming(exc, args.controller) from None
    intensity = open_loop_rms(structure, modes=modes)["disturbance_intensity"]
    return structure, modes, controller, plant, intensity


def _simulate(args):
    from cemsim.control.evaluate import REPORT
    from cemsim.timedomain import cpot_test, decay_test, dwell_test, frf_test, random_test
    from cemsim.timedomain.experiments import CPOT_MAX_GAIN, report_mode_frequencies

    if args.plot and args.test != "dwell":
        raise CemsimError("--plot draws the dwell test: give --test dwell")
    if args.plot:
        from cemsim.viz.plots import check_image_path

        check_image_path(args.plot)
    if args.gain != 1.0 and args.test in ("dwell", "cpot"):
        raise CemsimError(f"--gain does not apply to --test {args.test} (dwell closes the loop at gain 1; cpot scans)")
    structure, modes, controller, plant, intensity = _loop_setup(args)
    first3 = sorted(report_mode_frequencies(plant, (7, 8, 9)))
    ref = REPORT.get(controller.name.replace("_", "-").split(" ")[0], {})
    dur = args.duration
    if args.test == "random":
        r = random_test(plant, controller, intensity, duration_s=dur or 120.0, gain=args.gain, delay=args.delay,
                        seed=args.seed)
        out = r.as_dict()
        out["report"] = {"measured_closed_loop": ref.get("measured_closed_loop"),
                         "measured_volts": ref.get("measured_volts")}
        if args.json:
            print(json.dumps(out, indent=2))
            return 0
        print(f"Random test of {controller.name}: {r.duration_s:g} s record at {controller.sample_rate_hz:g} Hz "
              f"(after {r.settle_s:g} s), "
              f"1-10 Hz thruster commands {r.disturbance_rms_volts:.3f} V RMS each, loop gain {r.gain:g}, "
              f"delay {r.delay}, seed {r.seed}")
        print(f"{'output':<10} {'simulated':>10} {'covariance':>11} {'sim/cov':>8} {'report meas.':>13}")
        meas = ref.get("measured_closed_loop") or {}
        for k, v in r.rms_arcsec.items():
            p = r.predicted_arcsec[k]
            print(f"{k + ' (as)':<10} {v:10.2f} {p:11.2f} {_ratio(v, p):>8} {meas.get(k, float('nan')):13.2f}")
        mv = ref.get("measured_volts") or [float("nan")] * 8
        for j, (v, p) in enumerate(zip(r.rms_volts, r.predicted_volts)):  # a zero-gain loop (LVF 1.1 u6): 0 / 0
            print(f"{'u' + str(j + 1) + ' (V)':<10} {v:10.4f} {p:11.4f} {_ratio(v, p):>8} {mv[j]:13.4f}")
        return 0
    if args.test == "dwell":
        r = dwell_test(plant, controller, first3, duration_s=dur or 20.0, delay=args.delay)
        out = r.as_dict()
        if args.plot:
            from cemsim.viz.plots import plot_dwell

            out["plot"] = str(plot_dwell(r, args.plot))
        if args.json:
            print(json.dumps(out, indent=2))
            return 0
        print(f"Dwell test of {controller.name}: sines at {', '.join(f'{f:.3f}' for f in r.frequencies_hz)} Hz, "
              f"{r.amplitude_volts:g} V on every thruster for {r.t_excite_s:g} s; loop closed at {r.t_close_s:g} s")
        print(f"{'output':<8} {'RMS 5 s before (as)':>20} {'after, closed':>14} {'after, open':>12} {'ratio':>7}")
        for k in r.rms_open_arcsec:
            a, b = r.rms_closed_arcsec[k], r.rms_open_loop_arcsec[k]
            print(f"{k:<8} {r.rms_open_arcsec[k]:20.2f} {a:14.2f} {b:12.2f} {a / b:7.3f}")
        if args.plot:
            print(f"wrote {out['plot']}")
        return 0
    if args.test in ("decay", "frf"):
        if args.test == "decay":
            r = decay_test(plant, controller, first3, gain=args.gain, duration_s=dur or 20.0, delay=args.delay)
            title = (f"Free-decay test of {controller.name} at loop gain {args.gain:g}: ERA (order {r.order}) on "
                     f"the free response after sines at the first three elastic modes")
        else:
            r = frf_test(plant, controller, intensity, gain=args.gain, duration_s=dur or 600.0, delay=args.delay,
                         seed=args.seed)
            title = (f"Closed-loop FRF test of {controller.name}: {r.duration_s:g} s random record, H1 FRF "
                     f"thrusters -> accelerometers, ERA (order {r.order}) on 0-12.5 Hz")
        out = r.as_dict()
        table = ref.get("closed_loop_damping_pct") or {}
        for row in out["modes"]:
            row["report_table_3_7_pct"] = table.get(str(row["report_mode"]))
        if args.json:
            print(json.dumps(out, indent=2))
            return 0
        print(title)
        print(f"{'mode':>4} {'model Hz':>9} {'model %':>8} {'ERA Hz':>8} {'ERA %':>7} {'report %':>9}")
        for row in out["modes"]:
            rep = row["report_table_3_7_pct"]
            print(f"{row['report_mode']:>4} {row['model_hz']:9.3f} {row['model_zeta_pct']:8.2f} {row['era_hz']:8.3f} "
                  f"{row['era_zeta_pct']:7.2f} {'-' if rep is None else f'{rep:.1f}':>9}")
        return 0
    r = cpot_test(plant, controller, intensity, duration_s=dur or 40.0, delay=args.delay, seed=args.seed)
    out = r.as_dict()
    out["report_cpot_limit"] = ref.get("cpot_limit")
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"CPOT test of {controller.name}: random 1-10 Hz disturbance, loop gain raised by 0.1")
    for g, q in zip(r.gains, r.growth):
        print(f"  gain {g:4.2f}: RMS growth over the record x{q:.3g}")
    rep = ref.get("cpot_limit")
    seen = (f"time-domain instability at gain {r.unstable_gain:g}" if math.isfinite(r.unstable_gain) else
            f"no divergence up to gain {max(r.gains):g} (the end of the scan)")
    limit = (f"{r.eigenvalue_limit:.3f}" if math.isfinite(r.eigenvalue_limit) else
             f"none up to gain {CPOT_MAX_GAIN:g}")
    print(f"{seen}; eigenvalue limit {limit}; report {'-' if rep is None else rep}")
    return 0


def _ratio(a, b):
    """a / b to three decimals, or "-" where b is zero (a loop of zero gain commands nothing)."""
    return f"{a / b:.3f}" if b else "-"


def _comma_items(text, option, what, example):
    """The items of a comma-separated option value; an empty item (``7,,8``, ``""``) is an error naming it."""
    items = [x.strip() for x in str(text).split(",")]
    if not any(items) or not all(items):
        raise CemsimError(f"{option} takes {what} separated by commas (e.g. {example}) with none empty, not {text!r}")
    return items


def _values(text, what):
    try:
        values = [float(v) for v in _comma_items(text, "--values", "numbers", "70,75")]
    except ValueError:
        raise CemsimError(f"--values must be comma-separated numbers ({what}), not {text!r}") from None
    if not values or any(not (v == v and abs(v) != float("inf")) for v in values):
        raise CemsimError(f"--values must be finite numbers ({what}), not {text!r}")
    return values


def _whatif(args):
    from cemsim import whatif
    from cemsim.damping.data import load_layout
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    _check_workers(args)
    if args.values is not None and args.study == "groups":
        raise CemsimError("--values sets the temperatures or loss scales; the groups study has none")
    layout = load_layout(args.layout)  # a bad layout fails before the model is built
    if args.study == "temperature":
        cases = whatif.temperature_cases(_values(args.values, "deg F") if args.values is not None else
                                         (70.0, 72.5, 75.0, 77.5, 79.5), layout)
    elif args.study == "loss":
        scales = _values(args.values, "loss-factor scales") if args.values is not None else (0.5, 1.0, 1.5, 2.0)
        if not all(0 < v <= whatif.MAX_SCALE for v in scales):
            raise CemsimError(f"--values: a loss-factor scale must lie in (0, {whatif.MAX_SCALE:g}], not "
                              f"{args.values!r}")
        cases = whatif.loss_factor_cases(scales, layout)
    else:
        cases = whatif.group_cases(layout)
    structure = build_structure(args.model)
    modes = solve_modes(structure)
    with _dask_client(args) as client:
        result = whatif.sweep(structure, cases, modes=modes, client=client, progress=not args.json)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    print(f"What-if study '{args.study}' on layout {layout.name} ({len(cases)} cases, {result.backend}); "
          f"open-loop reductions from the undamped plant (Table 2.1 ID), 1-10 Hz thruster disturbance")
    print(result.table())
    return 0


def _sensitivity(args):
    from cemsim.sensitivity import parameter_sensitivity

    _check_workers(args)
    if args.plot:
        from cemsim.viz.plots import check_image_path

        check_image_path(args.plot)
        check_writable(args.plot)
    names = None
    if args.parameters is not None:
        names = _comma_items(args.parameters, "--parameters", "parameter names",
                             "node_mass,gimbal_mass")
    with _dask_client(args) as client:
        result = parameter_sensitivity(args.model, names, step=args.step, controller=args.controller, client=client,
                                       progress=not args.json)
    a14 = result.controller == "h2-a1.4"
    if args.plot:
        result.plot(args.plot, requirement=0.6 if a14 else None)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    lo, hi = result.reduction_range("y")
    n = len(result.parameters)
    print(f"Parameter sensitivity of {result.model} ({n} parameter{'s' if n > 1 else ''}, step "
          f"{100 * result.step:g} %, {2 * n + 1} models, {result.backend}); {result.controller} "
          "re-synthesized on every model and closed on that model's evaluation plant")
    print(result.table())
    base = result.base["controller"].get("reduction_y")
    print(f"average y reduction over all models: {100 * lo:.1f} .. {100 * hi:.1f} %"
          + (f" (the report's A1.4 expectation, accepted from 60 %: the base model's {100 * base:.1f} % "
             f"{'meets' if base >= 0.6 else 'misses'} it)" if a14 and base is not None and math.isfinite(base)
             else ""))
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _mode_list(text):
    try:
        numbers = [int(x) for x in _comma_items(text, "--modes", "mode numbers", "7,8,9")]
    except ValueError:
        raise CemsimError(f"--modes takes mode numbers separated by commas (e.g. 7,8,9), not {text!r}") from None
    if not numbers or min(numbers) < 1:
        raise CemsimError(f"--modes takes mode numbers >= 1 separated by commas (e.g. 7,8,9), not {text!r}")
    return numbers


def _view(args):
    from cemsim.viz.scene import check_scene_path

    out = args.out or ("modes.html" if args.what == "modes" else "model.glb")
    suffix = check_scene_path(out)  # before the (slow) model
    if args.what == "model" and suffix != ".glb":
        raise CemsimError(f"{out}: `view model` writes a .glb mesh; animated mode shapes: `view modes --out FILE.html`")
    if args.what == "model":
        given = [o for o, v in (("--modes", args.modes), ("--scale", args.scale), ("--frames", args.frames),
                                ("--fmax", args.fmax)) if v is not None]
        if given:
            raise CemsimError(f"{', '.join(given)}: for 'view modes', not 'view model'")
    args.modes = "7,8,9" if args.modes is None else args.modes
    args.frames = 24 if args.frames is None else args.frames
    args.fmax = 30.0 if args.fmax is None else args.fmax
    numbers = _mode_list(args.modes)
    from cemsim.viz.scene import MAX_FRAMES

    if not 4 <= args.frames <= MAX_FRAMES or args.frames % 4:
        raise CemsimError(f"--frames must be a multiple of 4 from 4 to {MAX_FRAMES}, got {args.frames}")
    from cemsim.structure import build_structure
    from cemsim.viz.scene import export_glb, mode_shape_html

    structure = build_structure(args.model, cross_check=False)
    if args.what == "model":
        print(f"wrote {export_glb(structure, out, cables=args.cables)}")
        return 0
    from cemsim.modal import solve_modes

    modes = solve_modes(structure, fmax=args.fmax)
    if max(numbers) > len(modes):
        raise CemsimError(f"mode {max(numbers)} does not exist below {args.fmax:g} Hz (--fmax): the modes are "
                          f"1..{len(modes)}")
    if suffix == ".glb":
        path = export_glb(structure, out, modes=modes, mode_numbers=numbers, scale=args.scale, cables=args.cables)
        print(f"wrote {path}: the model and modes {', '.join(map(str, numbers))} at their peak (meshes "
              f"'model', {', '.join(f'mode_{n}' for n in numbers)})")
        return 0
    path, frames = mode_shape_html(structure, modes, numbers, out, scale=args.scale, n_frames=args.frames,
                                   cables=args.cables)
    for f in frames:
        print(f"mode {f.mode_number:>3}: {f.freq_hz:7.3f} Hz  {f.description}  (scale {f.scale:.4g} m sqrt(kg))")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, offline)")
    return 0


def _record(args):
    from cemsim.viz.recording import check_mcap_path

    check_mcap_path(args.out)  # before the (slow) model
    from cemsim.timedomain import random_test
    from cemsim.viz.recording import write_mcap

    structure, modes, controller, plant, intensity = _loop_setup(args)
    if args.scene_rate > controller.sample_rate_hz:  # before the random test (recording.record checks it too)
        raise CemsimError(f"--scene-rate {args.scene_rate:g} Hz is above the loop's {controller.sample_rate_hz:g} Hz: "
                          "the truss can be drawn at most once per sample")
    mode_shapes = None
    if controller.plant == "damped":  # the plant's modal coordinates belong to the damped structure's shapes
        import numpy as np

        from cemsim.plant.build import damped_modal_data

        mode_shapes = damped_modal_data(structure, controller.layout)[2][:, np.asarray(plant.mode_numbers) - 1]
    r = random_test(plant, controller, intensity, duration_s=args.duration, seed=args.seed, keep_history=True)
    written = write_mcap(args.out, r, structure, modes, mode_shapes=mode_shapes, scene_rate_hz=args.scene_rate,
                         magnification=args.magnification,
                         metadata={"model": structure.name, "plant": plant.source})
    print(f"Random test of {controller.name}: {r.duration_s:g} s at {controller.sample_rate_hz:g} Hz "
          f"(after {r.settle_s:g} s), seed {r.seed}; "
          f"RMS LOS oss1x {r.rms_arcsec['oss1x']:.2f} arc-sec")
    for topic, info in written["topics"].items():
        extra = f", x{info['magnification']:.4g} magnified" if "magnification" in info else ""
        print(f"  {topic:<24} {info['messages']:>7} messages  {info['units']}{extra}")
    print(f"wrote {written['path']} ({written['bytes'] / 1e6:.1f} MB, zstd)")
    return 0


_COMMANDS = {"plant": _plant, "design": _design, "simulate": _simulate, "whatif": _whatif,
             "modes": _modes, "elements": _elements, "reproduce": _reproduce, "calibrate": _calibrate, "mse": _mse,
             "crosscheck": _crosscheck, "openloop": _openloop,
             "dampers": _dampers, "plot": _plot, "view": _view, "record": _record,
             "sensitivity": _sensitivity}


def main(argv=None):
    """Entry point of the ``cemsim`` console script; returns the exit status.

    Bad input: one line ``cemsim: error: ...`` on stderr and status 2. SIGINT / SIGTERM: one line and status 130 /
    143, files being written left as they were (:mod:`cemsim.io.atomic`). Warnings (numpy's overflow warnings ...)
    raised during a command are held back: printed after a successful run, dropped before an error line.
    """
    import warnings

    from cemsim.io.signals import raise_on_signals

    parser = _build_parser()
    args = parser.parse_args(argv)
    with raise_on_signals(), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        try:
            status = _COMMANDS[args.command](args)
        except CemsimError as exc:
            _close_progress_bars()
            print(f"cemsim: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM as cemsim.errors.Interrupted
            _close_progress_bars()
            name = getattr(exc, "signal_name", "SIGINT")
            print(f"cemsim: {args.command} stopped by {name}: files it was writing were not replaced",
                  file=sys.stderr)
            return getattr(exc, "exit_status", 130)
        except BrokenPipeError:  # pragma: no cover - e.g. piped into head
            return 0
    for text in dict.fromkeys(f"cemsim: warning: {_one_line(w.message)}" for w in caught):
        print(text, file=sys.stderr)
    return status


def _close_progress_bars():
    """End the progress bars a failed command left open, so that its message starts a line of its own."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        with contextlib.suppress(Exception):
            bar.close()


def _one_line(message):
    """A message on one line (library messages may span several)."""
    return " ".join(str(message).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
