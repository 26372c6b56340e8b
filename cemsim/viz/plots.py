"""Matplotlib pictures of models and results (a leaf module: nothing in the pipeline imports it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cemsim.structure import load_model

__all__ = ["DEFAULT_PAIRS", "check_image_path", "plot_dwell", "plot_frf", "plot_model", "plot_sigma"]

IN = 0.0254


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise RuntimeError("plots need matplotlib: pip install matplotlib") from exc
    return plt


def check_image_path(out):
    """Raise :class:`~cemsim.errors.CemsimError` unless ``out`` has an image suffix matplotlib can write and lies
    in an existing, writable folder (as every other file cemsim writes: a mistyped folder is not created)."""
    from cemsim.errors import CemsimError, check_writable

    check_writable(out)

    plt = _pyplot()
    fig = plt.figure()
    try:
        supported = fig.canvas.get_supported_filetypes()
    finally:
        plt.close(fig)
    suffix = Path(out).suffix.lower().lstrip(".")
    if suffix not in supported:
        raise CemsimError(f"{out}: cannot write an image of type {suffix or '(none)'!r}; use one of "
                          f"{', '.join(sorted(supported))}")


def _save(plt, fig, out, dpi):
    from cemsim.errors import CemsimError
    from cemsim.io.atomic import atomic_path

    out = Path(out)
    try:
        check_image_path(out)
        with atomic_path(out) as tmp:  # an interrupted run leaves an earlier picture intact
            fig.savefig(tmp, dpi=dpi)
    except (OSError, ValueError) as exc:
        raise CemsimError(f"cannot write {out}: {exc}") from None
    finally:
        plt.close(fig)
    return out


def plot_model(model=None, out="model.png", cable_clip_in=80.0):
    """Draw a model as a 3D wireframe with a side elevation and write it to an image file.

    Members are coloured by group; thrusters (red) and accelerometers (blue) are arrows along their
    directions with their numbers; payloads (plates, gimbals) are squares at their centres of mass;
    cables run up to their ceiling devices (triangles), clipped at ``cable_clip_in`` in the 3D view.

    Parameters
    ----------
    model : ModelDefinition, str, path or None
        The model (default: the shipped default model).
    out : str or path
        Image file to write (format from the suffix, e.g. .png, .pdf, .svg).

    Returns
    -------
    pathlib.Path
        The file written.
    """
    plt = _pyplot()
    from matplotlib.lines import Line2D

    definition = model if hasattr(model, "node_xyz") else load_model(model)
    xyz = definition.node_xyz / IN
    index = {n: i for i, n in enumerate(definition.node_names)}
    groups = sorted({m.group for m in definition.members if m.kind != "cable"})
    cmap = plt.get_cmap("tab20")
    colour = {g: cmap(k % 20) for k, g in enumerate(groups)}

    body_mask = np.array(definition.node_component) != "cable"
    body = xyz[body_mask]
    top_of_body = body[:, 2].max()
    clip = top_of_body + cable_clip_in

    fig = plt.figure(figsize=(16, 12))
    grid = fig.add_gridspec(3, 1, height_ratios=[1.6, 1.0, 0.8], left=0.05, right=0.80, top=0.96,
                            bottom=0.05, hspace=0.12)
    ax = fig.add_subplot(grid[0], projection="3d")
    side = fig.add_subplot(grid[1])
    plan = fig.add_subplot(grid[2])
    for m in definition.members:
        seg = np.array([xyz[index[m.nodes[0]]], xyz[index[m.nodes[1]]]])
        if m.kind == "cable":
            if seg[:, 2].min() >= clip:
                continue
            seg[:, 2] = np.minimum(seg[:, 2], clip)
            col, lw = "0.45", 0.8
        else:
            col, lw = colour[m.group], 0.6
        ax.plot(*seg.T, color=col, lw=lw)
        side.plot(seg[:, 0], seg[:, 2], color=col, lw=lw * 0.8)
        plan.plot(seg[:, 0], seg[:, 1], color=col, lw=lw * 0.8)
    span = np.ptp(body, axis=0).max()
    arrow = 0.05 * span
    for stations, c, label in ((definition.thrusters, "red", "T"), (definition.accelerometers, "blue", "A")):
        for st in stations:
            p = xyz[index[st.node]]
            d = st.direction * arrow * (1.0 if label == "T" else 0.7)
            ax.quiver(*p, *d, color=c, lw=1.5, arrow_length_ratio=0.3)
            ax.text(*(p + d * 1.15), f"{label}{st.index}", color=c, fontsize=7)
            for view, (i, j) in ((side, (0, 2)), (plan, (0, 1))):
                if abs(d[i]) + abs(d[j]) > 1e-9:
                    view.annotate("", xy=(p[i] + d[i], p[j] + d[j]), xytext=(p[i], p[j]),
                                  arrowprops=dict(arrowstyle="->", color=c, lw=1.2))
                view.annotate(f"{label}{st.index}", (p[i] + d[i], p[j] + d[j]), color=c, fontsize=6)
    for p in definition.payloads:
        cg = p.cg / IN
        marker = "D" if "gimbal" in p.name else "s"
        ax.scatter(*cg, marker=marker, s=40, color="k")
        ax.text(*cg, " " + p.name.replace("_", " "), fontsize=7)
        side.scatter(cg[0], cg[2], marker=marker, s=30, color="k")
        plan.scatter(cg[0], cg[1], marker=marker, s=30, color="k")
    for c in definition.cables:
        bottom = xyz[index[c.node]]
        ax.scatter(*bottom, marker="^", color="darkgreen", s=30)
        side.scatter(bottom[0], bottom[2], marker="^", s=40, color="darkgreen")
        plan.scatter(bottom[0], bottom[1], marker="^", s=40, color="darkgreen")
        plan.annotate(f"cable to PESD {c.device_id}\n({c.length / IN:.0f} in)", (bottom[0], bottom[1]),
                      fontsize=6, xytext=(4, 4), textcoords="offset points", color="darkgreen")
    centre = body.mean(axis=0)
    half = np.ptp(body, axis=0).max() / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half / 4, centre[1] + half / 4)
    ax.set_zlim(centre[2] - half / 4, centre[2] + half / 4)
    ax.set_box_aspect((4, 1, 1))
    ax.set_xlabel("x (in)")
    ax.set_ylabel("y (in)")
    ax.set_zlabel("z (in)")
    ax.set_title(f"{definition.name}: {len(definition.members)} members, {len(definition.node_names)} nodes, "
                 f"{len(definition.payloads)} rigid payloads (cables clipped {cable_clip_in:g} in above the top)")
    for view, ylabel, title in ((side, "z (in)", "side elevation (x-z)"), (plan, "y (in)", "plan (x-y)")):
        view.set_aspect("equal")
        view.set_xlabel("x (in)")
        view.set_ylabel(ylabel)
        view.set_title(title, fontsize=9)
        view.grid(alpha=0.3)
    handles = [Line2D([], [], color=colour[g], lw=2, label=g) for g in groups]
    handles += [Line2D([], [], color="0.45", lw=2, label="suspension cables"),
                Line2D([], [], color="red", lw=2, label="thruster"),
                Line2D([], [], color="blue", lw=2, label="accelerometer"),
                Line2D([], [], color="k", marker="s", ls="", label="plate (square) / gimbal (diamond)"),
                Line2D([], [], color="darkgreen", marker="^", ls="", label="cable attachment")]
    fig.legend(handles=handles, loc="center right", fontsize=6, ncol=1, frameon=False)
    return _save(plt, fig, out, dpi=130)


# --------------------------------------------------------------------------------------------------------------
# Frequency responses of the plant (report Figs. 2.24-2.29 and Appendix B style)
# --------------------------------------------------------------------------------------------------------------
DEFAULT_PAIRS = (("accel_1", "thruster_1"), ("accel_3", "thruster_3"), ("accel_4", "thruster_4"),
                 ("accel_7", "thruster_7"), ("oss1_x", "thruster_1"), ("oss1_y", "thruster_3"))


def _plants_for(plants):
    if not isinstance(plants, dict):
        plants = {"plant": plants}
    if not plants:
        raise ValueError("no plant to plot")
    return plants


def _freq_grid(plants, f_range, n):
    lo, hi = f_range
    if not (0 < lo < hi):
        raise ValueError(f"frequency range must satisfy 0 < low < high (Hz), got {f_range!r}")
    f = np.geomspace(lo, hi, n)
    extra = [p.freq_hz[(p.freq_hz > lo) & (p.freq_hz < hi)] for p in plants.values()]
    return np.unique(np.concatenate([f] + [e * (1 + d) for e in extra for d in (-1e-3, 0.0, 1e-3)]))


def plot_frf(plants, out="frf.png", pairs=DEFAULT_PAIRS, f_range=(0.05, 30.0), n=2500):
    """Bode magnitude and phase of (output, input) pairs of one or more plants, in the report's units.

    Parameters
    ----------
    plants : cemsim.plant.ModalPlant or dict label -> ModalPlant
        E.g. ``{"undamped": p0, "damped phase2_60": p1}`` to overlay them.
    out : str or path
        Image file to write.
    pairs : sequence of (output, input)
        Signal names, e.g. ``("accel_3", "thruster_3")`` (in/s^2/V) or ``("oss1_x", "thruster_1")`` (arc-sec/V).
    f_range : (float, float)
        Frequency range (Hz), logarithmic axis.
    n : int
        Points (the modes' frequencies are added).

    Returns
    -------
    Path
    """
    from cemsim.plant.model import report_unit

    plants = _plants_for(plants)
    f = _freq_grid(plants, f_range, n)
    plt = _pyplot()
    ncol = min(3, len(pairs))
    nrow = -(-len(pairs) // ncol)
    fig, axes = plt.subplots(2 * nrow, ncol, figsize=(5.2 * ncol, 4.4 * nrow), squeeze=False, sharex=True)
    outs = sorted({o for o, _ in pairs})
    ins = sorted({i for _, i in pairs})
    for label, plant in plants.items():
        resp = plant.frequency_response(f, inputs=ins, outputs=outs).in_report_units()
        for k, (o, i) in enumerate(pairs):
            r, c = divmod(k, ncol)
            h = resp[o, i]
            axes[2 * r, c].loglog(f, np.abs(h), lw=0.9, label=label)
            axes[2 * r + 1, c].semilogx(f, np.degrees(np.angle(h)), lw=0.9, label=label)
    for k, (o, i) in enumerate(pairs):
        r, c = divmod(k, ncol)
        axes[2 * r, c].set_title(f"{o} / {i}", fontsize=9)
        axes[2 * r, c].set_ylabel(f"|H| ({report_unit(o)}/V)")
        axes[2 * r + 1, c].set_ylabel("phase (deg)")
        axes[2 * r + 1, c].set_yticks([-180, -90, 0, 90, 180])
        axes[2 * r + 1, c].set_xlabel("frequency (Hz)")
        for ax in (axes[2 * r, c], axes[2 * r + 1, c]):
            ax.grid(alpha=0.3, which="both")
    for k in range(len(pairs), nrow * ncol):
        r, c = divmod(k, ncol)
        axes[2 * r, c].axis("off")
        axes[2 * r + 1, c].axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Thruster command to accelerometer / LOS frequency responses (actuator/sensor dynamics, delay)",
                 fontsize=10)
    fig.tight_layout()
    return _save(plt, fig, out, dpi=120)


def plot_sigma(plants, out="sigma.png", f_range=(0.05, 30.0), n=2500):
    """Maximum singular values of the thrusters -> LOS (arc-sec/V, 6 x 8, report Fig. 2.24 style, ``losperf``)
    and thrusters -> accelerometers (in/s^2/V, 8 x 8, ``lacperf``) responses of one or more plants.

    Parameters as :func:`plot_frf`. Returns the Path written.
    """
    plants = _plants_for(plants)
    f = _freq_grid(plants, f_range, n)
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    for label, plant in plants.items():
        thr = [s for s in plant.inputs if s.startswith("thruster_")]
        for ax, prefix in ((axes[0], "oss"), (axes[1], "accel_")):
            outs = [s for s in plant.outputs if s.startswith(prefix)]
            if not outs:
                continue
            h = plant.frequency_response(f, inputs=thr, outputs=outs).in_report_units().response
            sv = np.linalg.svd(np.moveaxis(h, -1, 0), compute_uv=False)
            ax.loglog(f, sv[:, 0], lw=0.9, label=f"{label}: max")
            ax.loglog(f, sv[:, -1], lw=0.6, ls=":", label=f"{label}: min")
    axes[0].set_ylabel("singular values (arc-sec/V)")
    axes[0].set_title("thrusters -> OSS LOS (6 x 8)", fontsize=9)
    axes[1].set_ylabel("singular values (in/s^2/V)")
    axes[1].set_title("thrusters -> accelerometers (8 x 8)", fontsize=9)
    for ax in axes:
        ax.set_xlabel("frequency (Hz)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(plt, fig, out, dpi=120)


def plot_dwell(result, out="dwell.png"):
    """The dwell test's LOS histories (report Figs. 2.27, 3.14, 3.30): OSS #1 x and y, arc-sec, against time.

    Parameters
    ----------
    result : cemsim.timedomain.DwellResult
    out : str or Path
        Image file.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, col, label in ((axes[0], 0, "OSS #1 x LOS"), (axes[1], 1, "OSS #1 y LOS")):
        ax.plot(result.t, result.los_open_loop[:, col], color="0.6", lw=0.8, label="loop kept open")
        ax.plot(result.t, result.los[:, col], color="C0", lw=0.9, label=f"{result.controller}: closed at "
                                                                        f"{result.t_close_s:g} s")
        ax.axvspan(0, result.t_excite_s, color="C1", alpha=0.08, lw=0)
        ax.axvline(result.t_close_s, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{label} (arc-sec)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"Dwell test: sines at {', '.join(f'{f:.3g}' for f in result.frequencies_hz)} Hz on all "
                      f"thrusters (shaded), {result.amplitude_volts:g} V each")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    return _save(plt, fig, out, 120)
