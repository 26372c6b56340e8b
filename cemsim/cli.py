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
                raise CemsimError("--workers/--scheduler need dask.distributed, a dependency of cemsim: reinstall "
                                  "cemsim with its dependencies (python -m pip install .)") from None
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
    p.add_argument("--monte-carlo", type=int, default=200, metavar="N",
                   help="cases of the reconstruction Monte Carlo, on a local dask cluster (default 200; 0 skips it)")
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
    p.add_argument("--frequency", action="store_true",
                   help="frequency-domain check: direct sparse solves vs modal sums (the default, and the only check "
                        "so far; accepted for scripts that name it)")
    p.add_argument("--damped", default="phase2_60", metavar="LAYOUT",
                   help="damper layout for the damped check (default phase2_60); 'none' skips it")
    p.add_argument("--no-adf", action="store_true",
                   help="skip the damped full exudyn model (ADF struts) against the direct solves")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("plant", help="modal state-space plant summary (states, signals, modes, sample rate)")
    _add_model(p)
    p.add_argument("--damped", default=None, metavar="LAYOUT",
                   help="damped plant: banded MSE modes of this damper layout (e.g. phase2_60)")
    p.add_argument("--ids", action="store_true",
                   help="apply the identified frequencies/damping (Table 2.1, or Table 2.3 with --damped)")
    p.add_argument("--form", choices=("mse", "adf"), default="mse",
                   help="damped plant form: real modes + MSE modal damping (default, the report's) or the reduced "
                        "ADF model (struts as Prony/ADF elements in modal coordinates, measured properties; with "
                        "--ids: Table 2.1's inherent damping on top)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--save", default=None, metavar="FILE.npz|FILE.mat",
                   help="write the continuous and 350 Hz ZOH matrices (A B C D, Ad Bd Cd Dd, Ts), signal names and "
                        "units (.npz numpy, .mat MATLAB)")
    p.add_argument("--units", choices=["report", "si"], default="report",
                   help="output units of --save: report (default; in/s^2, in/s, arc-sec: a cemsim controller's "
                        "inputs, connectable by name) or si (m/s^2, m/s, rad; names suffixed _si)")

    p = sub.add_parser("openloop", help="predicted open-loop RMS LOS for random thruster disturbances (Table 3.1)")
    _add_model(p)
    p.add_argument("--damped", default=None, metavar="LAYOUT", help="also the passively damped plant (Table 4.17)")
    p.add_argument("--form", choices=("mse", "adf"), default="mse",
                   help="damped plant form: MSE modal damping (default) or the reduced ADF model")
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
    p.add_argument("--seed", type=_seed, default=1, metavar="N",
                   help="random, frf, cpot: random generator seed (default 1; dwell and decay are deterministic)")
    p.add_argument("--gain", type=_nonnegative_float, default=1.0, metavar="K",
                   help="random, decay, frf: loop gain multiplier (default 1; 0 is the open loop); refused by dwell "
                        "(closes the loop at gain 1) and cpot (scans the gain)")
    p.add_argument("--delay", choices=["sample", "pade"], default="sample",
                   help="computational delay: an exact one-sample delay (default) or the analysis' Pade filter")
    p.add_argument("--plot", default=None, metavar="FILE", help="dwell: write the LOS histories to this image")
    p.add_argument("--uff", default=None, metavar="FILE.uff",
                   help="write the test's records to a universal file (SI, dataset 58 with units): random, dwell and "
                        "decay: time histories; frf: the H1 FRFs thrusters -> accelerometers")
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("whatif", help="damper what-if studies: added damping and open-loop LOS per case "
                                      "(banded MSE), serial or on a dask cluster")
    p.add_argument("study", choices=["temperature", "loss", "groups"],
                   help="temperature: design-equation properties at --values deg F (default 70,72.5,75,77.5,79.5); "
                        "loss: measured loss factors scaled by --values (default 0.5,1,1.5,2); groups: the layout, "
                        "then without each damper group in turn")
    _add_model(p)
    p.add_argument("--layout", default="phase2_60", metavar="NAME_OR_PATH", help="damper layout (default phase2_60)")
    p.add_argument("--values", default=None, metavar="V,...",
                   help="temperature: temperatures (deg F); loss: loss-factor scales; refused by groups")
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

    view_help = "3D views: animated mode shapes (offline HTML page, meshcat) or the model mesh (GLB)"
    p = sub.add_parser("view", help=view_help, description=view_help + ". `view modes` takes the options of both "
                       "targets and its own; `view model` only those of both (the others are refused).")
    p.add_argument("what", choices=["modes", "model"],
                   help="modes: mode shapes animated in a self-contained HTML page (.html) or the modes at their "
                        "peak as meshes (.glb); model: the model as a tube mesh (.glb)")
    both = p.add_argument_group("options of both targets (view modes, view model)")
    _add_model(both)
    both.add_argument("--out", default=None, metavar="FILE",
                      help="output: modes .html (animated) or .glb (peaks), model .glb (default modes.html / "
                           "model.glb)")
    both.add_argument("--cables", action="store_true", help="also draw the suspension cables")
    both.add_argument("--live", action="store_true",
                      help="serve the drawing in a live meshcat viewer on 127.0.0.1 (prints its address) until "
                           "Ctrl-C, instead of writing --out")
    both.add_argument("--bind", default=None, metavar="ADDRESS",
                      help="with --live: the address to listen on; only 127.0.0.1 (or localhost) is accepted: the "
                           "viewer has no authentication (from another machine: ssh -L 7000:127.0.0.1:7000 HOST)")
    only = p.add_argument_group("options of `view modes` only")
    only.add_argument("--modes", default=None, metavar="N,N,...",
                      help="mode numbers as `cemsim modes` lists them (default 7,8,9: the first elastic modes)")
    only.add_argument("--scale", type=_positive_float, default=None, metavar="X",
                      help="factor on the mass-normalized shapes, m sqrt(kg) (default: peak 8 %% of the model "
                           "length)")
    only.add_argument("--frames", type=int, default=None, metavar="N",
                      help="animated page (.html) only: frames per cycle, a multiple of 4 (default 24)")
    only.add_argument("--fmax", type=_positive_float, default=None, metavar="HZ",
                      help="modes solved up to this frequency (Hz; default 30)")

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
    p.add_argument("--encoding", choices=["protobuf", "json"], default="protobuf",
                   help="message encoding: protobuf (default; Foxglove's official foxglove.SceneUpdate schema and a "
                        "protobuf message per numeric channel) or json (JSON schemas)")

    p = sub.add_parser("export", help="write a model for other tools: NASTRAN bulk data (.bdf) or a universal file "
                                      "(.uff: nodes, trace lines, mode shapes)")
    p.add_argument("what", choices=["bdf", "uff"],
                   help="bdf: GRID, CROD/PROD/MAT1, CONM2, RBE2 + CELAS2, GRAV/LOAD, with $cemsim comments for what "
                        "bulk data cannot hold (read back by --model FILE.bdf); uff: datasets 164, 2411, 82, 55")
    _add_model(p)
    p.add_argument("--out", required=True, metavar="FILE", help="the file to write (.bdf/.dat/.nas, or .uff/.unv)")
    p.add_argument("--rigid", choices=["springs", "rbe2"], default=None,
                   help="bdf: payload attachments as cemsim's penalty springs (RBE2 to attachment points + CELAS2, "
                        "default: the same model) or RBE2 on the truss nodes (rigid; the attachment flexibility is "
                        "lost)")
    p.add_argument("--modes", default=None, metavar="N,N,...", help="uff: mode numbers (default: all below --fmax)")
    p.add_argument("--fmax", type=_positive_float, default=None, metavar="HZ",
                   help="uff: modes solved up to this frequency (Hz; default 30)")

    plot_help = "pictures (matplotlib): the model, plant frequency responses, singular values, MAC matrices"
    p = sub.add_parser("plot", help=plot_help, description=plot_help + ". Each option group says which targets "
                       "take it; an option given to a target that does not take it is refused.")
    p.add_argument("what", choices=["model", "frf", "sigma", "mac"],
                   help="model: 3/4 view, side elevation and plan; frf: Bode plots of output/input pairs (unwrapped "
                        "phase, the report's identified frequencies marked); sigma: singular values of thrusters -> "
                        "LOS and thrusters -> accelerometers; mac: MAC matrix of two sets of modes (--versus)")
    every = p.add_argument_group("options of every target (plot model, plot frf, plot sigma, plot mac)")
    _add_model(every)
    every.add_argument("--out", default=None, metavar="FILE", help="output image (default: WHAT.png)")
    responses = p.add_argument_group("options of `plot frf` and `plot sigma` (--damped and --fmax: `plot mac` too)")
    responses.add_argument("--damped", default=None, metavar="LAYOUT",
                           help="overlay the passively damped plant of this damper layout (e.g. phase2_60); mac: the "
                                "layout of --versus damped (default phase2_60)")
    responses.add_argument("--ids", action="store_true", help="identified frequencies/damping (Tables 2.1/2.3)")
    responses.add_argument("--fmin", type=_positive_float, default=None, metavar="HZ",
                           help="lowest frequency (Hz; default 0.05)")
    responses.add_argument("--fmax", type=_positive_float, default=None, metavar="HZ",
                           help="highest frequency (Hz; default 30); mac: modes up to this frequency (Hz; default 12)")
    frf = p.add_argument_group("options of `plot frf` only")
    frf.add_argument("--pairs", default=None, metavar="OUT:IN,...",
                     help="output:input pairs, e.g. accel_3:thruster_3,oss1_x:thruster_1 (default: four collocated "
                          "accelerometer pairs and OSS #1 x and y)")
    mac = p.add_argument_group("options of `plot mac` only")
    mac.add_argument("--versus", default=None, metavar="damped|self|MODEL",
                     help="the second set of modes: damped (the banded MSE modes of --damped, default phase2_60), "
                          "self (AutoMAC) or another model file (.toml or .bdf, sharing node names)")
    mac.add_argument("--dofs", choices=["all", "stations"], default=None,
                     help="all common DOFs, mass-weighted (default), or the 8 accelerometer axes (what a test sees: "
                          "with --versus self, which modes the sensors cannot tell apart)")

    # stations (issue 15): the station options of a model and, with --evaluate, the station study
    p = sub.add_parser("stations", help="the thruster/accelerometer station options the model declares and, with "
                                        "--evaluate, the search on the report's closed-loop evidence (Tables 3.1, "
                                        "3.2, 3.4) validated on held-out tables (3.3, 3.5-3.7, 4.17, 4.18)")
    _add_model(p)
    p.add_argument("--evaluate", action="store_true",
                   help="search the combinations and evaluate the calibration and held-out evidence (minutes)")
    p.add_argument("--plates", default=None, metavar="NAME,...",
                   help="--evaluate: search only these plates (payload names; default all)")
    p.add_argument("--max-sweeps", type=int, default=3, metavar="N",
                   help="--evaluate: sweeps over the plates at most (default 3)")
    p.add_argument("--max-expensive", type=int, default=20, metavar="N",
                   help="--evaluate: per plate step at most N candidates get the A1.4 evidence, in order of their "
                        "cheap cost (default 20)")
    _add_workers(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_optimize_and_sweep(sub)
    return parser


def _add_optimize_and_sweep(sub):
    """The parsers of ``optimize`` (damper placement) and ``sweep`` (spec-file sweeps and Monte Carlo studies)."""
    p = sub.add_parser("optimize", help="damper placement: the fewest dampers that meet Table 4.16's required "
                                        "damping, or the least RMS LOS for a count (greedy by MSE, then swaps)")
    _add_model(p)
    p.add_argument("--objective", choices=["required-damping", "los"], default="required-damping",
                   help="required-damping (default): the fewest dampers giving the modes their required total "
                        "damping; los: the least average RMS LOS (open loop, or closed with --controller) for "
                        "--budget dampers")
    p.add_argument("--budget", type=int, default=None, metavar="N",
                   help="the most dampers (required-damping) or their count (los); default 60, phase2_60's")
    p.add_argument("--type-budget", default=None, metavar="TYPE=N,...",
                   help="the most units per damper type (default phase2_60's: phase1_longeron=12,"
                        "phase2_longeron=32,phase2_diagonal=16)")
    p.add_argument("--required", default=None, metavar="MODE=PCT,...",
                   help="required total damping (%%) per Table 2.1 report mode (default Table 4.16's modes 10-23: "
                        "10=1.35,11=2.1,20=1.25,21=1.5,22=0.5,23=2.1)")
    p.add_argument("--properties", choices=["measured", "predicted", "design"], default="measured",
                   help="damper properties: Table 4.12 (default), Table 4.10 or the design equations")
    p.add_argument("--temperature", type=float, default=None, metavar="F",
                   help="VEM temperature of --properties design (deg F, 70-79.5)")
    p.add_argument("--controller", default=None, metavar="H2_NAME",
                   help="los: close this H2 controller on every damped plant (closed-loop LOS objective)")
    p.add_argument("--resynthesize", action="store_true",
                   help="los with --controller: re-design the controller on each damped plant")
    p.add_argument("--out", default="optimized_layout.toml", metavar="LAYOUT.toml",
                   help="write the found layout here (default optimized_layout.toml; any --layout/--damped reads it)")
    _add_workers(p)
    p.add_argument("--json", action="store_true", help="print JSON")

    p = sub.add_parser("sweep", help="a sweep or Monte Carlo study described in a spec file, resumable, results in "
                                     "SQLite, on a local dask cluster by default")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep specification (examples/sweeps/)")
    p.add_argument("--out", required=True, metavar="RESULTS.sqlite",
                   help="the results database (created, or resumed: the cases it holds are skipped)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local dask.distributed cluster of N worker processes (default: one per core); 0: serial")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a running dask.distributed scheduler (e.g. tcp://127.0.0.1:8786)")
    p.add_argument("--summary", action="store_true",
                   help="print quantiles of every result and where the report's values fall in them")
    p.add_argument("--plot", default=None, metavar="FILE", help="write histograms with the report's values marked")
    p.add_argument("--json", action="store_true", help="print JSON")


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
    # whole names: the columns are as wide as the longest name (the report's names run to 36 characters)
    wd = max([len("description")] + [len(row["description"]) for row in table])
    wr = max([len("report mode")] + [len(m.description) for m in matches])
    print(f"{'mode':>4}  {'freq (Hz)':>10}  {'description':<{wd}}  {'report mode':<{wr + 4}}  {'report Hz':>9}  "
          f"{'error':>8}")
    for row in table:
        m = by_mode.get(row["index"])
        rep = "" if m is None else (f"{m.index:>3} {m.description:<{wr}}  {m.freq_hz:9.3f}  "
                                    f"{m.error_pct:+6.1f} %")
        print(f"{row['index']:>4}  {row['freq_hz']:10.4f}  {row['description']:<{wd}}  {rep}".rstrip())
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
    wg = max([len("group")] + [len(r["group"]) for r in rows])  # whole group names
    wt = max([len("type")] + [len(r["type"]) for r in rows])
    print(f"{'id':>5}  {'group':<{wg}} {'bay':>4} {'type':<{wt}} {'length (in)':>11} {'k (lb/in)':>11} "
          f"{'static (lb)':>11}")
    for r in rows:
        bay = "" if r["bay"] is None else r["bay"]
        print(f"{r['id']:>5}  {r['group']:<{wg}} {bay:>4} {r['type']:<{wt}} {r['length'] / IN:11.3f} "
              f"{r['stiffness'] / (LBF / IN):11.1f} {r['static_force'] / LBF:11.3f}")
    return 0


def _reproduce(args):
    from cemsim.reproduce import reproduce

    if args.monte_carlo < 0:
        raise CemsimError(f"--monte-carlo must be >= 0 (0 skips it), got {args.monte_carlo}")
    result = reproduce(args.out, progress=not args.json, monte_carlo=args.monte_carlo)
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
        print(f"{'':<21}  {'design':^15}  {'Table 4.10 (predicted)':^33}  "
              f"{'Table 4.12 (measured)':^33}".rstrip())
        print(f"{'band':>4} {'ref Hz':>6} {'band Hz':<9}  {'k kip/in':>8} {'eta':>6}  {'k kip/in':>8} {'eta':>6} "
              f"{'k ratio':>7} {'eta ratio':>9}  {'k kip/in':>8} {'eta':>6} {'k ratio':>7} {'eta ratio':>9}")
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
    if args.what != "mac":
        given = [o for o, v in (("--versus", args.versus), ("--dofs", args.dofs)) if v is not None]
        if given:
            raise CemsimError(f"{', '.join(given)}: for 'plot mac', not 'plot {args.what}'")
    if args.what == "mac":
        return _plot_mac(args, out)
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
    from cemsim.progress import Steps
    from cemsim.structure import build_structure
    from cemsim.viz.plots import DEFAULT_PAIRS, plot_frf, plot_sigma

    steps = Steps(f"plot {args.what}", ["model", "modes", "plants", "drawing"])
    structure = build_structure(args.model)
    steps.advance()
    modes = solve_modes(structure)
    steps.advance()
    plants = {"undamped" + (" (Table 2.1 ID)" if args.ids else ""): plant_from_modes(modes, identified=args.ids)}
    if args.damped is not None:
        plants[f"damped {args.damped}" + (" (Table 2.3 ID)" if args.ids else "")] = damped_plant(
            structure, args.damped, identified=args.ids, undamped_modes=modes)
    steps.advance()
    if pairs:
        first = next(iter(plants.values()))
        first.output_index([o for o, _ in pairs])  # unknown names: a SignalError naming them
        first.input_index([i for _, i in pairs])
    if args.what == "frf":
        from cemsim.plant import TABLE_2_1_IDENTIFIED, TABLE_2_3_IDENTIFIED

        reference = {"report Table 2.1 ID (undamped test)": [v[2] for v in TABLE_2_1_IDENTIFIED.values()]}
        if args.damped is not None:
            reference["report Table 2.3 ID (damped test)"] = [v[0] for v in TABLE_2_3_IDENTIFIED.values()]
        path = plot_frf(plants, out, pairs or DEFAULT_PAIRS, (args.fmin, args.fmax), reference_hz=reference)
    else:
        path = plot_sigma(plants, out, (args.fmin, args.fmax))
    steps.advance()
    print(f"wrote {path}")
    return 0


def _short(text, width=40):
    """``text`` cut at a word boundary to at most ``width`` characters (an ellipsis marks the cut)."""
    if len(text) <= width:
        return text
    return text[:width - 1].rsplit(" ", 1)[0] + "\u2026"


def _plot_mac(args, out):
    """``cemsim plot mac``: the modes of --model against --versus (damped, self or a model file)."""
    import numpy as np

    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure
    from cemsim.viz.plots import model_mac, plot_mac

    given = [o for o, v in (("--ids", args.ids or None), ("--pairs", args.pairs), ("--fmin", args.fmin))
             if v is not None]
    if given:
        raise CemsimError(f"{', '.join(given)}: not for 'plot mac'")
    versus = args.versus or "damped"
    if args.damped is not None and versus != "damped":
        raise CemsimError("--damped names the layout of --versus damped")
    fmax = 12.0 if args.fmax is None else args.fmax
    dofs = args.dofs or "all"
    structure = build_structure(args.model, cross_check=False)
    modes = solve_modes(structure, fmax=fmax)
    names = modes.describe()
    rows = [f"{k + 1}  {f:.3f} Hz  {_short(names[k])}" for k, f in enumerate(modes.freq_hz)]
    if versus == "damped":
        from cemsim.plant.build import damped_modal_data, track_modes

        layout = args.damped or "phase2_60"
        freq, zeta, phi = damped_modal_data(structure, layout)
        keep = freq <= fmax
        freq, zeta, phi = freq[keep], zeta[keep], phi[:, keep]
        tracked = track_modes(structure, phi, modes)
        cols = [f"{k + 1}  {f:.3f} Hz  {100 * z:.2f} %" + (f"  ({t + 1})" if t >= 0 else "")
                for k, (f, z, t) in enumerate(zip(freq, zeta, tracked))]
        other, title = structure, f"{structure.name}: undamped modes vs damped {layout} (banded MSE) modes"
        col_title = f"damped {layout} modes (total damping; tracked undamped mode)"
    elif versus == "self":
        phi, cols, other = modes.phi, rows, structure
        title = f"{structure.name}: AutoMAC of the modes below {fmax:g} Hz"
        col_title = "modes"
    else:
        other = build_structure(versus, cross_check=False)
        other_modes = solve_modes(other, fmax=fmax)
        phi = other_modes.phi
        other_names = other_modes.describe()
        cols = [f"{k + 1}  {f:.3f} Hz  {_short(other_names[k])}" for k, f in enumerate(other_modes.freq_hz)]
        title = f"{structure.name} ({structure.definition.source_path}) vs {other.definition.source_path}"
        col_title = f"modes of {Path(versus).name}"
    m = model_mac(structure, modes.phi, other, phi, dofs=dofs)
    where = ("on the 8 accelerometer axes (unweighted)" if dofs == "stations"
             else "mass-weighted, common DOFs")
    path = plot_mac(m, out, rows, cols, f"{title}\nMAC {where}, modes below {fmax:g} Hz",
                    f"{'undamped ' if versus == 'damped' else ''}modes of {structure.name}", col_title)
    if versus == "self":
        off = m - np.diag(np.diag(m))
        i, j = np.unravel_index(int(np.argmax(off)), off.shape)
        print(f"wrote {path}: {m.shape[0]} x {m.shape[1]} AutoMAC ({where}); largest off-diagonal {off[i, j]:.3f} "
              f"(modes {i + 1} and {j + 1}), {int(np.sum(np.triu(off, 1) > 0.8))} pairs above 0.8")
        return 0
    best = m.max(axis=1)
    print(f"wrote {path}: {m.shape[0]} x {m.shape[1]} MAC ({where}); best match per mode: median "
          f"{np.median(best):.3f}, lowest {best.min():.3f} (mode {int(np.argmin(best)) + 1})")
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
                      temperature_F=args.temperature, exact=not args.no_exact, groups=_mse_modes(args),
                      progress=not args.json)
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
            print(f"  {group:<50} {pct:7.2f} %")
        print("  by bay:")
        for key, pct in list(shares["bays"].items())[:12]:
            print(f"  {key:<50} {pct:7.2f} %")
    return 0


def _crosscheck(args):
    from cemsim.crosscheck import frequency_crosscheck
    from cemsim.structure import build_structure

    structure = build_structure(args.model)
    show = not args.json
    results = {"undamped": frequency_crosscheck(structure, progress=show)}
    if args.damped.lower() != "none":
        results["damped"] = frequency_crosscheck(structure, layout=args.damped, progress=show)
        results["damped_real_modes_mse"] = frequency_crosscheck(structure, layout=args.damped, complex_modes=False,
                                                                progress=show)
    adf = None
    if args.damped.lower() != "none" and not args.no_adf:  # the damped full model with ADF struts (issue 14)
        from cemsim.crosscheck import damped_full_crosscheck
        from cemsim.damping.adf import prony_dampers

        adf = damped_full_crosscheck(structure, prony_dampers(structure, args.damped, "measured"))
    if args.json:
        out = {k: r.as_dict() for k, r in results.items()}
        if adf is not None:
            out["damped_full_adf"] = adf.as_dict()
        print(json.dumps(out, indent=2))
        return 0
    if adf is not None:
        print(f"\ndamped full exudyn model ({adf.dampers}) vs the direct complex-stiffness solves: peak of sigma_max "
              "near each ADF pole 1-10 Hz")
        print(f"{'mode':>4} {'Hz':>7} {'zeta %':>6}  {'outputs':<15} {'full':>11} {'vs Prony law':>12} "
              f"{'vs band data':>12}")
        for p in adf.peaks:
            print(f"{p['mode']:>4} {p['freq_hz']:7.3f} {p['damping_pct']:6.2f}  {p['outputs']:<15} "
                  f"{p['peak_full']:11.4e} {p['error_vs_prony_pct']:11.4f}% {p['error_vs_bands_pct']:11.3f}%")
        print(f"max error vs the Prony law {adf.max_error_vs_prony_pct:.4f} %, vs the band data "
              f"{adf.max_error_vs_bands_pct:.3f} % (below 2 Hz the band data are extrapolated differently)")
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

    if args.save:
        from cemsim.plant.saved import PLANT_FORMATS

        if Path(args.save).suffix not in PLANT_FORMATS:
            raise CemsimError(f"--save writes the plant as .npz or .mat, not {args.save}")
        check_writable(args.save)
    elif args.units != "report":
        raise CemsimError("--units sets the units of the matrices --save writes: give --save FILE")
    from cemsim.progress import Steps

    if args.damped is None:
        names = ["model", "modes", "plant"]
    elif args.form == "adf":
        names = ["model"] + (["undamped modes"] if args.ids else []) + ["ADF plant"]
    else:
        names = ["model", "banded MSE"] + (["undamped modes"] if args.ids else []) + ["plant"]
    steps = Steps("plant", names, enabled=not args.json)
    structure = build_structure(args.model)
    steps.advance()
    if args.damped is not None and args.form == "adf":
        modes = None
        if args.ids:
            modes = solve_modes(structure)
            steps.advance()
        plant = damped_plant(structure, args.damped, inherent=args.ids, form="adf", undamped_modes=modes)
    elif args.damped is not None:
        from cemsim.plant.build import damped_modal_data

        modal_data = damped_modal_data(structure, args.damped)  # what damped_plant computes first
        steps.advance()
        modes = None
        if args.ids:
            modes = solve_modes(structure)
            steps.advance()
        plant = damped_plant(structure, args.damped, identified=args.ids, modal_data=modal_data,
                             undamped_modes=modes)
    else:
        modes = solve_modes(structure)
        steps.advance()
        plant = plant_from_modes(modes, identified=args.ids)
    steps.advance()
    summary = plant.summary()
    if args.save:
        from cemsim.plant.saved import save_plant

        save_plant(plant, args.save, units=args.units)
        summary["saved"] = {"path": str(args.save), "units": plant.signal_units(args.units)}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"Plant {summary['source']}: {summary['states']} states, {len(summary['inputs'])} inputs, "
          f"{len(summary['outputs'])} outputs, {len(summary['modes_kept'])} modes "
          f"({min(summary['freq_hz']):.3f}-{max(summary['freq_hz']):.2f} Hz), sample rate "
          f"{summary['sample_rate_hz']:g} Hz")
    print(f"  inputs:  {', '.join(summary['inputs'])} (V)")
    print(f"  outputs: {', '.join(summary['outputs'])} (SI inside; to_statespace() and --save export in/s^2, "
          "in/s, arc-sec by default)")
    print(f"  thruster dynamics eq. 2.8, Bessel 100 Hz filter, 1-sample Pade delay: "
          f"{'yes' if summary['dynamics'] else 'no'}")
    if summary["overrides"]:
        print(f"  identified overrides ({len(summary['overrides'])}):")
        print(f"  {'mode':>4} {'report':>6} {'Hz from':>8} {'Hz':>8} {'zeta % from':>11} {'zeta %':>7}  description")
        for o in summary["overrides"]:
            rep = "-" if o["report_mode"] is None else o["report_mode"]
            print(f"  {o['mode']:>4} {rep:>6} {o['freq_hz_from']:8.4f} {o['freq_hz']:8.4f} "
                  f"{o['damping_pct_from']:11.3f} {o['damping_pct']:7.3f}  {o['description']}")
    if args.save:
        print(f"wrote {args.save}: A B C D (continuous), Ad Bd Cd Dd (ZOH, Ts = {plant.sample_period:.6g} s), "
              f"signal names and units ({args.units}: outputs in "
              f"{', '.join(sorted(set(plant.signal_units(args.units)[o] for o in plant.outputs)))})")
    return 0


def _openloop(args):
    from cemsim.modal import solve_modes
    from cemsim.openloop import KEYS, TABLE_3_1, TABLE_4_17, open_loop_rms
    from cemsim.progress import Steps
    from cemsim.structure import build_structure

    steps = Steps("openloop", ["model", "modes", "undamped LOS"] + (
        [f"damped plant ({args.form})", "damped LOS"] if args.damped else []), enabled=not args.json)
    structure = build_structure(args.model)
    steps.advance()
    modes = solve_modes(structure)
    steps.advance()
    result = open_loop_rms(structure, damped=args.damped, intensity=args.intensity, form=args.form, modes=modes,
                           on_step=steps.advance)
    steps.close()
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    how = result["calibration"] or "given"
    print(f"Open-loop RMS LOS (arc-sec), 1-10 Hz random thruster commands of equal intensity "
          f"W = {result['disturbance_intensity']:.4g} V^2 s ({how})")
    if result["fitted_ratios"]:
        print(f"(the model was calibrated to Table 3.1's ratios of {', '.join(result['fitted_ratios'])} to oss1x: "
              "those undamped values are fitted, not predicted; the damped ones are predictions)")
    if result["damped"] and result["damped"].get("form") == "adf":
        print("(damped: the reduced ADF model, the struts' damping on Table 2.1's identified inherent damping)")
    elif result["damped"]:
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
    from cemsim.progress import Steps

    steps = Steps("design", ["model", "modes", "synthesis", "evaluation"],
                  enabled=not (args.json or args.auto_tune))  # --auto-tune has its own bar
    structure = build_structure(args.model)
    steps.advance()
    modes = solve_modes(structure)
    steps.advance()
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
        steps.advance()
        if args.save_spec:
            from cemsim.io.atomic import write_text

            write_text(args.save_spec, lvf_spec_toml(design.spec))
        extra["lvf_design"] = design.as_dict()
        text.append(design.summary())
        result = evaluate_controller(controller, structure, modes=modes)
        steps.advance()
    else:
        controller = build_controller(args.controller, modes, tuned=args.tuned)
        steps.advance()
        result = evaluate_controller(controller, structure, modes=modes)
        steps.advance()
        if args.tuned:
            spec = tuned_spec
            model = structure.definition.name
            extra["tuned"] = {"factors": spec.tuned_factors, "model": spec.tuned_model, "source": spec.tuned_source}
            text.append(f"Tuned weights of {spec.name} for {spec.tuned_model}: "
                        + ", ".join(f"{g} x{k:.4g}" for g, k in spec.tuned_factors.items())
                        + f" ({spec.tuned_source})"
                        + ("" if model == spec.tuned_model else
                           f"\nNOTE: they were tuned on {spec.tuned_model}, this run uses the model {model}"))
    steps.close()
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
    from cemsim.progress import Steps
    from cemsim.structure import build_structure

    controller = controller_from(args.controller, modes=None)
    steps = Steps(args.command, ["model", "modes", "controller", "plant", "disturbance"],
                  enabled=not getattr(args, "json", False))
    structure = build_structure(args.model)
    steps.advance()
    modes = solve_modes(structure)
    steps.advance()
    if controller is None:
        controller = controller_from(args.controller, modes=modes)
    steps.advance()
    try:
        plant = evaluation_plant(modes, controller.plant, controller.layout, controller.sample_rate_hz)
    except CemsimError as exc:  # e.g. a saved controller's damper layout: name the file it came from
        raise naming(exc, args.controller) from None
    steps.advance()
    intensity = open_loop_rms(structure, modes=modes)["disturbance_intensity"]
    steps.advance()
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
    if args.uff:
        from cemsim.exchange.uff import check_uff_path

        if args.test == "cpot":
            raise CemsimError("--uff writes the records of --test random, dwell, decay or frf; cpot keeps none")
        check_uff_path(args.uff)
    structure, modes, controller, plant, intensity = _loop_setup(args)
    first3 = sorted(report_mode_frequencies(plant, (7, 8, 9)))
    ref = REPORT.get(controller.name.replace("_", "-").split(" ")[0], {})
    dur = args.duration
    if args.test == "random":
        r = random_test(plant, controller, intensity, duration_s=dur or 120.0, gain=args.gain, delay=args.delay,
                        seed=args.seed, keep_history=bool(args.uff))
        out = r.as_dict()
        if args.uff:
            out["uff"] = str(_simulate_uff(args, structure, r))
        out["report"] = {"measured_closed_loop": ref.get("measured_closed_loop"),
                         "measured_volts": ref.get("measured_volts")}
        if args.json:
            print(json.dumps(out, indent=2))
            return 0
        print(f"Random test of {controller.name}: {r.duration_s:g} s record at {controller.sample_rate_hz:g} Hz "
              f"(after {r.settle_s:g} s), "
              f"1-10 Hz thruster commands {r.disturbance_rms_volts:.3f} V RMS each, loop gain {r.gain:g}, "
              f"delay {r.delay}, seed {r.seed}")
        print(f"{'output':<15} {'simulated':>10} {'covariance':>11} {'sim/cov':>8} {'report meas.':>13}")
        meas = ref.get("measured_closed_loop") or {}
        for k, v in r.rms_arcsec.items():
            p = r.predicted_arcsec[k]
            print(f"{k + ' (arc-sec)':<15} {v:10.2f} {p:11.2f} {_ratio(v, p):>8} {meas.get(k, float('nan')):13.2f}")
        mv = ref.get("measured_volts") or [float("nan")] * 8
        for j, (v, p) in enumerate(zip(r.rms_volts, r.predicted_volts)):  # a zero-gain loop (LVF 1.1 u6): 0 / 0
            print(f"{'u' + str(j + 1) + ' (V)':<15} {v:10.4f} {p:11.4f} {_ratio(v, p):>8} {mv[j]:13.4f}")
        if args.uff:
            print(f"wrote {out['uff']}: time histories (UFF 58, SI) of the LOS, commands, disturbances and "
                  "accelerometers")
        return 0
    if args.test == "dwell":
        r = dwell_test(plant, controller, first3, duration_s=dur or 20.0, delay=args.delay)
        out = r.as_dict()
        if args.uff:
            out["uff"] = str(_simulate_uff(args, structure, r))
        if args.plot:
            from cemsim.viz.plots import plot_dwell

            out["plot"] = str(plot_dwell(r, args.plot))
        if args.json:
            print(json.dumps(out, indent=2))
            return 0
        print(f"Dwell test of {controller.name}: sines at {', '.join(f'{f:.3f}' for f in r.frequencies_hz)} Hz, "
              f"{r.amplitude_volts:g} V on every thruster for {r.t_excite_s:g} s; loop closed at {r.t_close_s:g} s")
        print("RMS LOS (arc-sec) over the 5 s before the loop closes and the 5 s after, closed or left open; "
              "ratio closed / open")
        print(f"{'output':<8} {'before':>20} {'after, closed':>14} {'after, open':>12} {'ratio':>7}")
        for k in r.rms_open_arcsec:
            a, b = r.rms_closed_arcsec[k], r.rms_open_loop_arcsec[k]
            print(f"{k:<8} {r.rms_open_arcsec[k]:20.2f} {a:14.2f} {b:12.2f} {a / b:7.3f}")
        if args.plot:
            print(f"wrote {out['plot']}")
        if args.uff:
            print(f"wrote {out['uff']}: time histories (UFF 58, SI) of the LOS and commands")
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
        if args.uff:
            out["uff"] = str(_simulate_uff(args, structure, r))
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
        if args.uff:
            print(f"wrote {out['uff']}: " + ("the free decays (UFF 58 time histories, SI)" if args.test == "decay"
                                            else "the H1 FRFs thrusters -> accelerometers (UFF 58, (m/s^2)/V)"))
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
    from cemsim.openloop import open_loop_rms
    from cemsim.progress import Steps

    cluster = bool(args.workers)
    steps = Steps("whatif", ["model", "modes", "undamped LOS"] + ([f"dask cluster ({args.workers} workers)"]
                                                                  if cluster else []), enabled=not args.json)
    structure = build_structure(args.model)
    steps.advance()
    modes = solve_modes(structure)
    steps.advance()
    baseline = open_loop_rms(structure, modes=modes)
    steps.advance()
    with _dask_client(args) as client:
        steps.close()  # the cluster is up: the sweep's own bar follows
        result = whatif.sweep(structure, cases, modes=modes, client=client, progress=not args.json,
                              baseline=baseline)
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
    from cemsim.progress import Steps

    # the models are built in the sweep (one a case, its bar); before it, only a local cluster takes long to start
    steps = Steps("sensitivity", [f"dask cluster ({args.workers} workers)"],
                  enabled=bool(args.workers) and not args.json)
    with _dask_client(args) as client:
        steps.close()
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

    if args.bind is not None and not args.live:
        raise CemsimError("--bind is the address of the live viewer: give --live too")
    if args.live:
        from cemsim.viz.meshcat_server import LOOPBACK

        if args.out is not None:
            raise CemsimError("--live serves the drawing in a browser, --out writes it to a file: give one of them")
        if args.bind not in (None, LOOPBACK, "localhost"):
            raise CemsimError(f"--bind {args.bind}: the live viewer listens on {LOOPBACK} only (it has no "
                              f"authentication); to look from another machine, forward the port: "
                              f"ssh -L 7000:{LOOPBACK}:7000 HOST")
    out = args.out or ("modes.html" if args.what == "modes" else "model.glb")
    if args.live:  # the live viewer draws what the page (modes) or the mesh (model) would hold
        suffix = ".html" if args.what == "modes" else ".glb"
    else:
        suffix = check_scene_path(out)  # before the (slow) model
    if args.what == "model" and suffix != ".glb":
        raise CemsimError(f"{out}: `view model` writes a .glb mesh; animated mode shapes: `view modes --out FILE.html`")
    if args.what == "model":
        given = [o for o, v in (("--modes", args.modes), ("--scale", args.scale), ("--frames", args.frames),
                                ("--fmax", args.fmax)) if v is not None]
        if given:
            raise CemsimError(f"{', '.join(given)}: for 'view modes', not 'view model'")
    if suffix == ".glb" and args.frames is not None:
        raise CemsimError("--frames: for the animated page (--out FILE.html); a .glb holds each mode at its peak")
    args.modes = "7,8,9" if args.modes is None else args.modes
    args.frames = 24 if args.frames is None else args.frames
    args.fmax = 30.0 if args.fmax is None else args.fmax
    numbers = _mode_list(args.modes)
    from cemsim.viz.scene import MAX_FRAMES

    if not 4 <= args.frames <= MAX_FRAMES or args.frames % 4:
        raise CemsimError(f"--frames must be a multiple of 4 from 4 to {MAX_FRAMES}, got {args.frames}")
    from cemsim.progress import Steps
    from cemsim.structure import build_structure
    from cemsim.viz.scene import export_glb, mode_shape_html

    drawing = "live viewer" if args.live else ("page" if suffix == ".html" else "mesh")
    steps = Steps(f"view {args.what}", ["model"] + (["modes"] if args.what == "modes" else []) + [drawing])
    structure = build_structure(args.model, cross_check=False)
    steps.advance()
    if args.what == "model" and args.live:
        return _view_live(args, structure, steps=steps)
    if args.what == "model":
        path = export_glb(structure, out, cables=args.cables)
        steps.advance()
        print(f"wrote {path}")
        return 0
    from cemsim.modal import solve_modes

    modes = solve_modes(structure, fmax=args.fmax)
    steps.advance()
    if max(numbers) > len(modes):
        raise CemsimError(f"mode {max(numbers)} does not exist below {args.fmax:g} Hz (--fmax): the modes are "
                          f"1..{len(modes)}")
    if args.live:
        return _view_live(args, structure, modes, numbers, steps=steps)
    if suffix == ".glb":
        path = export_glb(structure, out, modes=modes, mode_numbers=numbers, scale=args.scale, cables=args.cables)
        steps.advance()
        print(f"wrote {path}: the model and modes {', '.join(map(str, numbers))} at their peak (meshes "
              f"'model', {', '.join(f'mode_{n}' for n in numbers)})")
        return 0
    path, frames = mode_shape_html(structure, modes, numbers, out, scale=args.scale, n_frames=args.frames,
                                   cables=args.cables)
    steps.advance()
    for f in frames:
        print(f"mode {f.mode_number:>3}: {f.freq_hz:7.3f} Hz  {f.description}  (scale {f.scale:.4g} m sqrt(kg))")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, offline)")
    return 0


def _view_live(args, structure, modes=None, numbers=(), steps=None):
    """Serve the drawing in a live meshcat viewer (127.0.0.1 only) until Ctrl-C or SIGTERM."""
    import time

    from cemsim.viz.scene import live_view

    args.interrupt_note = ": the live viewer was shut down"
    vis = live_view(structure, modes, numbers, scale=args.scale, n_frames=args.frames, cables=args.cables,
                    open=False)
    if steps is not None:
        steps.advance()
    server = vis.window.server_proc
    try:
        what = f"modes {', '.join(map(str, numbers))}" if numbers else "the model"
        print(f"serving {structure.name}, {what}, at {vis.url()} (listening on 127.0.0.1 only); Ctrl-C stops",
              flush=True)
        while server.poll() is None:
            time.sleep(0.25)
        raise CemsimError(f"the meshcat server stopped (exit status {server.returncode})")
    finally:
        if server.poll() is None:
            server.terminate()
            try:
                server.wait(timeout=10)
            except Exception:  # noqa: BLE001 - it must not outlive the command
                server.kill()
                server.wait()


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
                         magnification=args.magnification, encoding=args.encoding,
                         metadata={"model": structure.name, "plant": plant.source})
    print(f"Random test of {controller.name}: {r.duration_s:g} s at {controller.sample_rate_hz:g} Hz "
          f"(after {r.settle_s:g} s), seed {r.seed}; "
          f"RMS LOS oss1x {r.rms_arcsec['oss1x']:.2f} arc-sec")
    for topic, info in written["topics"].items():
        extra = f", x{info['magnification']:.4g} magnified" if "magnification" in info else ""
        print(f"  {topic:<24} {info['messages']:>7} messages  {info['units']}{extra}")
    print(f"wrote {written['path']} ({written['bytes'] / 1e6:.1f} MB, zstd, {written['encoding']}; log times from "
          f"the start {_utc(written['start_time_ns'])})")
    return 0


def _utc(ns):
    """A wall-clock time (ns since the Unix epoch) as ISO 8601 UTC to the millisecond."""
    import time

    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(ns // 1_000_000_000)) + f".{ns // 1_000_000 % 1000:03d}Z"


def _stations(args):
    from cemsim.stations import current_stations, search_stations, station_options, stations_label
    from cemsim.structure import load_model

    _check_workers(args)
    if args.max_sweeps < 1:
        raise CemsimError(f"--max-sweeps must be >= 1, got {args.max_sweeps}")
    if args.max_expensive < 1:
        raise CemsimError(f"--max-expensive must be >= 1, got {args.max_expensive}")
    if not args.evaluate and (args.plates or args.workers or args.scheduler):
        raise CemsimError("--plates, --workers and --scheduler belong to --evaluate")
    definition = load_model(args.model)
    options = station_options(definition)
    today = current_stations(definition, options)
    if not args.evaluate:
        if args.json:
            print(json.dumps({"model": definition.name, "stations": {str(p): c.as_dict() for p, c in today.items()},
                              "combinations": options.count(), "distinct_axes": options.distinct_axes,
                              "candidates": {str(p): {"plate": cs[0].plate, "source": options.sources[p],
                                                      "placements": [c.label for c in cs]}
                                             for p, cs in options.pairs.items()}}, indent=2))
            return 0
        print(f"Station options of {definition.name} (models/README.md, 'Station options'):")
        print(options.table())
        print(f"the model's stations: {stations_label(today)}")
        return 0
    plates = None if args.plates is None else _comma_items(args.plates, "--plates", "plate names",
                                                            "forward_plate,tower_plate")
    unknown = [p for p in plates or () if p not in options.plates]
    if unknown:
        raise CemsimError(f"--plates: no station options on plate {unknown[0]!r} (plates: "
                          f"{', '.join(options.plates)})")
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    modes = solve_modes(build_structure(definition, cross_check=False))
    with _dask_client(args) as client:
        study = search_stations(modes, client=client, progress=not args.json, max_sweeps=args.max_sweeps,
                                max_expensive=args.max_expensive, plates=plates)
    if args.json:
        print(json.dumps(study.as_dict(), indent=2))
        return 0
    c = study.counts
    print(f"Station study of {study.model}: {study.options['combinations']:,} combinations; block-coordinate "
          f"descent over {', '.join(study.options['plates'])} ({len(study.steps)} plate steps, {study.backend}): "
          f"{c['cheap']} candidates with the cheap evidence (Tables 3.4, 3.1), {c['expensive']} with A1.4 (Table "
          f"3.2); dropped: {c['pruned_unstable']} unstable, {c['pruned_by_bound']} by the bound, {c['cut_by_cap']} "
          f"by the cap; {study.timing_s['wall']:.0f} s wall")
    print(study.table())
    return 0


def _export(args):
    out = Path(args.out)
    if args.what == "bdf":
        from cemsim.structure.nastran import BDF_SUFFIXES, write_bdf

        if args.modes is not None or args.fmax is not None:
            raise CemsimError("--modes/--fmax are for 'export uff'")
        if out.suffix.lower() not in BDF_SUFFIXES:
            raise CemsimError(f"--out: a NASTRAN deck is written as {', '.join(BDF_SUFFIXES)}, not {args.out}")
        check_writable(out)
        from cemsim.structure import load_model

        info = write_bdf(load_model(args.model), out, rigid=args.rigid or "springs")
        cards = ", ".join(f"{k} {v}" for k, v in info["cards"].items())
        print(f"wrote {out}: {cards}; payloads: "
              + ("RBE2 to attachment points + CELAS2 penalty springs (cemsim's model)" if info["rigid"] == "springs"
                 else "RBE2 on the truss nodes (rigid attachments)"))
        return 0
    from cemsim.exchange.uff import check_uff_path, write_model_uff

    if args.rigid is not None:
        raise CemsimError("--rigid is for 'export bdf'")
    check_uff_path(out)
    numbers = None if args.modes is None else _mode_list(args.modes)
    from cemsim.modal import solve_modes
    from cemsim.structure import build_structure

    structure = build_structure(args.model, cross_check=False)
    modes = solve_modes(structure, fmax=args.fmax or 30.0)
    if numbers is not None and max(numbers) > len(modes.freq_hz):
        raise CemsimError(f"--modes: mode {max(numbers)} does not exist below {args.fmax or 30.0:g} Hz (the modes are "
                          f"1..{len(modes.freq_hz)})")
    write_model_uff(structure, modes, out, numbers)
    n = len(modes.freq_hz) if numbers is None else len(numbers)
    print(f"wrote {out}: units (164, SI), {len(structure.definition.node_names) + len(structure.definition.payloads)} "
          f"nodes (2411), trace lines (82), {n} mode shapes (55, mass-normalized, m per sqrt(kg))")
    return 0


def _simulate_uff(args, structure, r):
    """Write a time-domain test's records to ``args.uff`` (SI)."""
    import numpy as np

    from cemsim.exchange.uff import plant_channel, write_test_uff

    arcsec = math.pi / 180 / 3600
    if args.test == "random":
        h = r.history
        names = list(h["los_names"])
        channels = ([plant_channel(structure, n) for n in names] + [plant_channel(structure, n) for n in h["u_names"]]
                    + [plant_channel(structure, f"d_{j + 1}") for j in range(h["d"].shape[1])]
                    + [plant_channel(structure, n) for n in h["meas_names"]])
        meas_si = h["meas"] * np.array([IN if n.startswith(("accel_", "vel_")) else 1.0 for n in h["meas_names"]])
        records = np.hstack([h["los"] * arcsec, h["u"], h["d"], meas_si])
        return write_test_uff(args.uff, structure, t=h["t"], records=records, channels=channels,
                              description=f"random test of {r.controller}, seed {r.seed}")
    if args.test == "dwell":
        los = [plant_channel(structure, n) for n in ("oss1_x", "oss1_y", "oss2_x", "oss2_y", "oss4_x", "oss4_y")]
        u = [plant_channel(structure, f"u_{j + 1}") for j in range(r.u.shape[1])]
        return write_test_uff(args.uff, structure, t=r.t, records=np.hstack([r.los * arcsec, r.u]), channels=los + u,
                              description=f"dwell test of {r.controller}")
    if args.test == "decay":
        channels = [plant_channel(structure, n) for n in r.outputs]
        scale = np.array([IN if n.startswith(("accel_", "vel_")) else 1.0 for n in r.outputs])  # LOS: rad
        return write_test_uff(args.uff, structure, t=r.t, records=r.response * scale, channels=channels,
                              description=f"free decay of {r.controller}")
    outputs = [plant_channel(structure, f"accel_{j + 1}") for j in range(r.frf.shape[1])]
    inputs = [plant_channel(structure, f"d_{j + 1}") for j in range(r.frf.shape[2])]
    return write_test_uff(args.uff, structure, f_hz=r.f_hz, frf=r.frf * IN, outputs=outputs, inputs=inputs,
                          description=f"closed-loop H1 FRF of {r.controller}, d -> accelerometers")


def _required_list(text):
    out = {}
    for item in _comma_items(text, "--required", "MODE=PCT pairs", "10=1.35,11=2.1"):
        mode, sep, pct = item.partition("=")
        try:
            m, v = int(mode), float(pct)
        except ValueError:
            m = v = None
        if not sep or m is None or m < 1 or not (0 < v < 100):
            raise CemsimError(f"--required takes MODE=PCT pairs (a report mode number and a damping in %, e.g. "
                              f"10=1.35), not {item!r}")
        out[m] = v
    return out


def _type_budget(text):
    out = {}
    for item in _comma_items(text, "--type-budget", "TYPE=N pairs", "phase2_longeron=20,phase2_diagonal=10"):
        name, sep, n = item.partition("=")
        if not sep or not n.strip().isdigit():
            raise CemsimError(f"--type-budget takes TYPE=N pairs (a damper type and a whole number), not {item!r}")
        out[name.strip()] = int(n)
    return out


def _optimize(args):
    from cemsim.damping.data import write_layout
    from cemsim.placement import optimize_placement

    _check_workers(args)
    if Path(args.out).suffix != ".toml":
        raise CemsimError(f"--out writes a layout file (TOML): give a .toml path, not {args.out}")
    check_writable(args.out)
    if args.budget is not None and args.budget < 1:
        raise CemsimError(f"--budget must be at least 1, got {args.budget}")
    required = _required_list(args.required) if args.required is not None else None
    if required is not None and args.objective != "required-damping":
        raise CemsimError("--required sets the required-damping objective's targets: not with --objective los")
    budget = _type_budget(args.type_budget) if args.type_budget is not None else None
    from cemsim.structure import build_structure

    structure = build_structure(args.model, cross_check=False)
    with _dask_client(args) as client:
        result = optimize_placement(structure, objective=args.objective, required=required, budget=args.budget,
                                    type_budget=budget, properties=args.properties, temperature_F=args.temperature,
                                    controller=args.controller, resynthesize=args.resynthesize, client=client,
                                    progress=not args.json, name=Path(args.out).stem)
    layout = result.layout
    if layout.members:
        write_layout(layout, args.out, header=[f"Written by cemsim optimize --objective {args.objective} on "
                                               f"{structure.name}: {result.message}"])
        import dataclasses

        result = dataclasses.replace(result, layout=dataclasses.replace(layout, path=str(args.out)))
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    print(f"Damper placement on {structure.name} ({args.objective}, {args.properties} damper properties, "
          f"{result.evaluations} layouts reanalysed, {result.backend})")
    print(result.table())
    print(f"wrote {args.out} (cemsim mse --layout {args.out}; openloop/plot --damped {args.out})" if layout.members
          else "no damper was placed: no layout written")
    return 0


class _Terminated(Exception):
    """SIGTERM during a sweep (raised by its signal handler, so that the cluster is closed)."""


def _sweep(args):
    import os
    import signal

    from cemsim import sweep as sw

    if args.workers is not None and args.workers < 0:
        raise CemsimError(f"--workers must be >= 0, got {args.workers}")
    if args.workers and args.scheduler:
        raise CemsimError("give --workers (a local cluster) or --scheduler (a running one), not both")
    if Path(args.out).suffix not in (".sqlite", ".db", ".sqlite3"):
        raise CemsimError(f"--out is an SQLite database: give a .sqlite path, not {args.out}")
    if not Path(args.out).exists():
        check_writable(args.out)
    if args.plot:
        from cemsim.viz.plots import check_image_path

        check_image_path(args.plot)
        check_writable(args.plot)
    spec = sw.load_sweep_spec(args.spec)
    pending = sw.pending_cases(spec, args.out)
    if args.workers is None and not args.scheduler:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        args.workers = min(cores, len(pending)) if len(pending) > 1 else 0
    elif not pending:
        args.workers, args.scheduler = 0, None

    def stop(signum, frame):
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        with _dask_client(args) as client:
            run = sw.run_sweep(spec, args.out, client=client, progress=True)
    except _Terminated:
        held = len(sw.pending_cases(spec, args.out, done=True))
        print(f"cemsim: sweep {spec.name!r} stopped by SIGTERM: {held} of {len(sw.generate_cases(spec))} cases are "
              f"in {args.out}; run the same command again to finish", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"cemsim: sweep {spec.name!r} interrupted; run the same command again to finish", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    out = {"run": run.as_dict()}
    if args.summary or args.json:
        out["summary"] = sw.summarize(args.out)
    if args.plot:
        out["plot"] = str(sw.plot_summary(args.out, args.plot))
    if args.json:
        from cemsim.jsonable import jsonable

        print(json.dumps(jsonable(out), indent=2))
        return 0
    rate = f", {run.cases_per_s:.2f} cases/s" if run.run else ""
    print(f"Sweep {run.name!r}: {run.total} cases, {run.skipped} already in {run.database}, {run.run} run "
          f"({run.failed} failed) on {run.backend} in {run.wall_s:.1f} s{rate}"
          + (f"; {run.lost} lost with their worker (run again to retry them)" if run.lost else ""))
    if args.summary:
        print(sw.summary_table(out["summary"]))
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


_COMMANDS = {"plant": _plant, "design": _design, "simulate": _simulate, "whatif": _whatif,
             "modes": _modes, "elements": _elements, "reproduce": _reproduce, "calibrate": _calibrate, "mse": _mse,
             "crosscheck": _crosscheck, "openloop": _openloop,
             "dampers": _dampers, "plot": _plot, "view": _view, "record": _record,
             "sensitivity": _sensitivity, "export": _export}
_COMMANDS["stations"] = _stations
_COMMANDS.update({"optimize": _optimize, "sweep": _sweep})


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
            note = getattr(args, "interrupt_note", ": files it was writing were not replaced")
            print(f"cemsim: {args.command} stopped by {name}{note}", file=sys.stderr)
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
