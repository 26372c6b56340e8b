"""Matplotlib pictures of models and results (a leaf module: nothing in the pipeline imports it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cemsim.structure import load_model

__all__ = ["DEFAULT_PAIRS", "check_image_path", "model_mac", "plot_dwell", "plot_frf", "plot_mac", "plot_model",
           "plot_sigma"]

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


#: Colours and legend names of the model's components (``component`` of members and nodes).
_COMPONENT_STYLE = {"main_truss": ("#1f4e79", "main truss"), "laser_tower": ("#c55a11", "laser tower"),
                    "reflector_tower": ("#7030a0", "reflector tower"), "suspension_truss": ("#548235",
                                                                                      "suspension trusses"),
                    "cable": ("0.45", "suspension cables")}
_OTHER_COLOURS = ("#bf9000", "#2e75b6", "#a9d18e", "#f4b183")


def _component_colours(components):
    out, k = {}, 0
    for c in components:
        if c in _COMPONENT_STYLE:
            out[c] = _COMPONENT_STYLE[c]
        else:
            out[c] = (_OTHER_COLOURS[k % len(_OTHER_COLOURS)], c.replace("_", " "))
            k += 1
    return out


def _place_labels(ax, items, fontsize=7, obstacles=()):
    """Annotate ``items`` (x, y, text, colour) in a 2D view without overlaps: each label takes the first of a ring
    of offsets whose box (estimated from the text length, in display pixels) hits no label placed before it and
    no marker of ``obstacles`` (data points)."""
    fig = ax.figure
    fig.canvas.draw()  # fixes the transforms
    scale = fig.dpi / 72.0
    char_w, line_h = 0.6 * fontsize * scale, 1.25 * fontsize * scale
    offsets = [(6, 5), (6, -13), (-6, 5), (-6, -13), (6, 17), (6, -25), (-6, 17), (-6, -25), (18, -4), (-18, -4),
               (6, 29), (6, -37)]
    r = 5 * scale
    placed = [(px - r, py - r, px + r, py + r) for px, py in (ax.transData.transform(o) for o in obstacles)]
    for x, y, text, colour in items:
        px, py = ax.transData.transform((x, y))
        lines = text.split("\n")
        w, h = max(map(len, lines)) * char_w, len(lines) * line_h
        for dx, dy in offsets:
            ox, oy = dx * scale, dy * scale
            left = px + ox if dx >= 0 else px + ox - w
            box = (left, py + oy, left + w, py + oy + h)
            if not any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in placed):
                break
        placed.append(box)
        ax.annotate(text, (x, y), xytext=(dx, dy), textcoords="offset points", fontsize=fontsize, color=colour,
                    ha="left" if dx >= 0 else "right", va="bottom",
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))


def plot_model(model=None, out="model.png", cable_clip_in=80.0):
    """Draw a model: a 3/4 view, the side elevation and the plan, coloured by component, with its stations.

    Members are coloured by component (main truss, towers, suspension trusses, cables), longerons drawn heavier
    than battens and diagonals; the thruster/accelerometer stations are arrows along their axes, numbered (a
    collocated thruster and accelerometer share one arrow; an axis normal to a view is a circled dot or cross);
    payloads are squares (plates) and diamonds (gimbals) at their centres of mass, named in the plan; cables
    run up to their ceiling devices, clipped at ``cable_clip_in`` above the structure.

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
    components = list(dict.fromkeys(m.component for m in definition.members))
    style = _component_colours(components)

    body_mask = np.array(definition.node_component) != "cable"
    body = xyz[body_mask] if body_mask.any() else xyz
    clip = body[:, 2].max() + cable_clip_in
    span = np.ptp(body, axis=0)

    pad = 0.04 * span.max()
    lo, hi = body.min(axis=0), body.max(axis=0)
    side_top = hi[2] + pad + (0.5 * cable_clip_in if definition.cables else 0.0)
    width = hi[0] - lo[0] + 2 * pad
    heights = [0.20 * width, side_top - lo[2] + pad, hi[1] - lo[1] + 2 * pad]  # equal scales in both 2D views
    fig_w = 15.0
    fig_h = fig_w * 0.92 * sum(heights) / width / 0.78 + 1.2
    fig = plt.figure(figsize=(fig_w, fig_h))
    grid = fig.add_gridspec(3, 1, height_ratios=heights, left=0.06, right=0.98, top=1 - 0.55 / fig_h,
                            bottom=0.95 / fig_h, hspace=0.22)
    ax = fig.add_subplot(grid[0], projection="3d")
    side = fig.add_subplot(grid[1])
    plan = fig.add_subplot(grid[2])
    heavy = {"longeron", "cable"}
    for m in definition.members:
        seg = np.array([xyz[index[m.nodes[0]]], xyz[index[m.nodes[1]]]])
        if m.kind == "cable":
            if seg[:, 2].min() >= clip:
                continue
            seg[:, 2] = np.minimum(seg[:, 2], clip)
        colour = style[m.component][0]
        lw = 1.1 if m.kind in heavy else 0.5
        ax.plot(*seg.T, color=colour, lw=lw * 0.8)
        side.plot(seg[:, 0], seg[:, 2], color=colour, lw=lw)
        plan.plot(seg[:, 0], seg[:, 1], color=colour, lw=lw)

    # stations: one arrow per node and axis, numbered; a collocated thruster/accelerometer pair shares it
    arrow = 0.04 * span.max()
    stations = {}
    for kind, group in (("T", definition.thrusters), ("A", definition.accelerometers)):
        for st in group:
            where = tuple(sorted((definition.aliases.get(n, n), round(w, 9)) for n, w in st.points))
            key = (where, tuple(np.round(st.direction, 6)))
            stations.setdefault(key, {}).setdefault(kind, []).append(st.index)
    colours = {"TA": "#c00000", "T": "red", "A": "blue"}
    labels = {side: [], plan: []}
    for (where, direction), kinds in stations.items():
        p = sum(w * xyz[index[n]] for n, w in where)  # a station at a plate centre: its nodes' centroid
        d = np.asarray(direction) * arrow
        both = "T" in kinds and "A" in kinds and kinds["T"] == kinds["A"]
        tag = "TA" if both else "T" if "T" in kinds else "A"
        colour = colours[tag]
        text = ",".join(map(str, kinds["T"])) if both else " ".join(f"{k}{','.join(map(str, v))}"
                                                                    for k, v in kinds.items())
        ax.quiver(*p, *d, color=colour, lw=1.4, arrow_length_ratio=0.35)
        for view, (i, j), normal in ((side, (0, 2), 1), (plan, (0, 1), 2)):
            if abs(d[i]) + abs(d[j]) > 1e-9 * arrow:
                view.annotate("", xy=(p[i] + d[i], p[j] + d[j]), xytext=(p[i], p[j]),
                              arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.3, mutation_scale=9))
                at = (p[i] + d[i], p[j] + d[j])
            else:  # along the view's normal: a dot (towards the viewer) or a cross
                toward = d[normal] > 0 if view is plan else d[normal] < 0  # side view looks along +y
                view.scatter([p[i]], [p[j]], s=36, facecolor="white", edgecolor=colour, lw=1.2, zorder=5)
                view.scatter([p[i]], [p[j]], s=10 if toward else 22, marker="o" if toward else "x", color=colour,
                             lw=1.0, zorder=6)
                at = (p[i], p[j])
            labels[view].append((*at, text, colour))
    for payload in definition.payloads:
        cg = payload.cg / IN
        marker = "D" if "gimbal" in payload.name else "s"
        ax.scatter(*cg, marker=marker, s=30, color="k", depthshade=False)
        side.scatter(cg[0], cg[2], marker=marker, s=28, color="k", zorder=4)
        plan.scatter(cg[0], cg[1], marker=marker, s=28, color="k", zorder=4)
        labels[plan].append((cg[0], cg[1], payload.name.replace("_", " "), "k"))
    hanging = {}  # cables seen at one point of the side view: one label
    for c in definition.cables:
        bottom = xyz[index[c.node]]
        ax.scatter(*bottom, marker="^", color="darkgreen", s=24, depthshade=False)
        side.scatter(bottom[0], bottom[2], marker="^", s=34, color="darkgreen", zorder=4)
        plan.scatter(bottom[0], bottom[1], marker="^", s=34, color="darkgreen", zorder=4)
        hanging.setdefault((round(bottom[0], 1), round(bottom[2], 1)), []).append(c)
    for (x, z), group in hanging.items():
        lengths = sorted({round(c.length / IN) for c in group})
        labels[side].append((x, z, f"{len(group)} cable{'s' * (len(group) > 1)}, "
                             f"{'/'.join(map(str, lengths))} in\nto PESD {', '.join(str(c.device_id) for c in group)}",
                             "darkgreen"))

    for view, (_, j), title in ((side, (0, 2), "side elevation (x-z), looking along +y"),
                                (plan, (0, 1), "plan (x-y), looking down")):
        view.set_aspect("equal")
        view.set_xlim(lo[0] - pad, hi[0] + pad)
        view.set_ylim(lo[j] - pad, side_top if view is side else hi[j] + pad)
        view.set_xlabel("x (in)")
        view.set_ylabel(f"{'zy'[view is plan]} (in)")
        view.set_title(title, fontsize=9, loc="left")
        view.grid(alpha=0.25)
    points = ([sum(w * xyz[index[definition.aliases.get(n, n)]] for n, w in st.points) for st in definition.thrusters]
              + [p.cg / IN for p in definition.payloads] + [xyz[index[c.node]] for c in definition.cables])
    for view, (i, j) in ((side, (0, 2)), (plan, (0, 1))):
        obstacles = [(x, y) for x, y, _, _ in labels[view]] + [(q[i], q[j]) for q in points]
        _place_labels(view, labels[view], fontsize=7.5, obstacles=obstacles)
    centre = 0.5 * (lo + hi)
    half = 0.5 * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(centre[1] - half[1] - pad, centre[1] + half[1] + pad)
    ax.set_zlim(lo[2] - pad, hi[2] + pad)
    ax.set_box_aspect((span[0], span[1] + 2 * pad, span[2] + 2 * pad), zoom=1.3)
    ax.view_init(elev=22, azim=-62)
    ax.set_xlabel("x (in)", labelpad=8)
    ax.set_ylabel("y (in)")
    ax.set_zlabel("z (in)")
    ax.tick_params(labelsize=7)
    ax.yaxis.set_major_locator(plt.MaxNLocator(3))
    ax.zaxis.set_major_locator(plt.MaxNLocator(4))
    fig.suptitle(f"{definition.name}: {len(definition.members)} members, {len(definition.node_names)} nodes, "
                 f"{len(definition.payloads)} rigid payloads, {len(definition.thrusters)} thrusters, "
                 f"{len(definition.accelerometers)} accelerometers (cables clipped {cable_clip_in:g} in above the "
                 "structure)", fontsize=11)
    handles = [Line2D([], [], color=style[c][0], lw=2.5, label=style[c][1]) for c in components]
    handles += [Line2D([], [], color=colours["TA"], marker=r"$\rightarrow$", ms=12, ls="",
                       label="thruster + accelerometer n (collocated)"),
                Line2D([], [], color="k", marker="s", ls="", label="plate"),
                Line2D([], [], color="k", marker="D", ls="", label="gimbal"),
                Line2D([], [], color="darkgreen", marker="^", ls="", label="cable attachment")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8.5, frameon=False,
               bbox_to_anchor=(0.5, 0.01))
    return _save(plt, fig, out, dpi=140)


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


def plot_frf(plants, out="frf.png", pairs=DEFAULT_PAIRS, f_range=(0.05, 30.0), n=2500, reference_hz=None):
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
    reference_hz : dict label -> sequence of float, optional
        The report's values to mark: e.g. ``{"Table 2.1 ID": [1.775, 2.432, ...]}`` (dotted lines with the
        label in the legend).

    The phase is unwrapped along frequency (continuous through the resonances and the actuator, filter and delay
    lags), starting within +-180 deg at the lowest frequency.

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
            phase = _continuous_phase_deg(plant, o, i, f, h)
            axes[2 * r + 1, c].semilogx(f, phase, lw=0.9, label=label)
    styles = ("k", "0.45", "C3")
    for k, (o, i) in enumerate(pairs):
        r, c = divmod(k, ncol)
        axes[2 * r, c].set_title(f"{o} / {i}", fontsize=9)
        axes[2 * r, c].set_ylabel(f"|H| ({report_unit(o)}/V)")
        axes[2 * r + 1, c].set_ylabel("phase, unwrapped (deg)")
        axes[2 * r + 1, c].yaxis.set_major_locator(plt.MaxNLocator(nbins=5, steps=[1.8, 3.6, 4.5, 9]))
        axes[2 * r + 1, c].set_xlabel("frequency (Hz)")
        for (label, freqs), colour in zip((reference_hz or {}).items(), styles):
            inside = [x for x in freqs if f_range[0] <= x <= f_range[1]]
            for j, x in enumerate(inside):
                for ax in (axes[2 * r, c], axes[2 * r + 1, c]):
                    ax.axvline(x, color=colour, ls=":", lw=0.8, label=label if (j == 0 and ax is axes[0, 0])
                               else None)
        for ax in (axes[2 * r, c], axes[2 * r + 1, c]):
            ax.grid(alpha=0.3, which="both")
    for k in range(len(pairs), nrow * ncol):
        r, c = divmod(k, ncol)
        axes[2 * r, c].axis("off")
        axes[2 * r + 1, c].axis("off")
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=8, frameon=False)
    fig.suptitle("Thruster command to accelerometer / LOS frequency responses (actuator/sensor dynamics, delay)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.035, 1, 1))
    return _save(plt, fig, out, dpi=120)


def _continuous_phase_deg(plant, output, inp, f, h):
    """The phase of ``h`` (one channel of ``plant`` at ``f`` Hz) unwrapped exactly, in degrees.

    ``np.unwrap`` of a lightly damped truss's response adds spurious turns of 360 deg wherever the grid steps over a
    close pole-zero pair (measured here on oss1_y/thruster_3: -3110 deg at 30 Hz on 2500 points, where the lag is
    -381 deg). The channel's phase is the sum of arg(j w - z) over its transmission zeros less arg(j w - p) over
    its poles, each term continuous in w: it is used when it agrees with the response's own phase modulo 360 deg
    within 0.5 deg at every point (2e-5 deg here), else the response is unwrapped numerically. The phase at the
    lowest frequency lies within +-180 deg.
    """
    import warnings

    wrapped = np.angle(h)
    try:
        import control

        A, B, C, D, _ = plant.matrices([inp], [output])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            zeros = np.asarray(control.ss(A, B, C, D).zeros(), complex)
        poles = np.linalg.eigvals(A)
        s = 2j * np.pi * np.asarray(f, float)
        phase = (np.sum(np.angle(s[:, None] - zeros[None, :]), axis=1)
                 - np.sum(np.angle(s[:, None] - poles[None, :]), axis=1))
        phase += wrapped[0] - phase[0]
        mismatch = np.abs(np.angle(np.exp(1j * (phase - wrapped))))
        if not (np.all(np.isfinite(phase)) and mismatch.max() < np.radians(0.5)):
            raise ArithmeticError
    except (ArithmeticError, ValueError, np.linalg.LinAlgError, ImportError):
        phase = np.unwrap(wrapped)
    phase = np.degrees(phase)
    return phase - 360.0 * np.round(phase[0] / 360.0)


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


# --------------------------------------------------------------------------------------------------------------
# MAC between two sets of modes
# --------------------------------------------------------------------------------------------------------------
def _station_rows(structure):
    """(8, ndof) rows of the accelerometer axes (the DOFs a test of the CEM measures)."""
    definition = structure.definition
    rows = np.zeros((len(definition.accelerometers), structure.ndof))
    for k, st in enumerate(definition.accelerometers):
        for n, w in st.points:  # a station at a plate centre senses its nodes' average motion
            rows[k, structure.node_dofs(n)] += w * np.asarray(st.direction, float)
    return rows


def model_mac(structure_a, phi_a, structure_b, phi_b, dofs="all"):
    """MAC matrix (rows: modes of A, columns: modes of B) between two models' mode shapes.

    Parameters
    ----------
    structure_a, structure_b : StructuralModel
        The same structure (e.g. undamped vs damped modes) or two models sharing node and payload names.
    phi_a, phi_b : ndarray, shape (ndof, n)
        Mode shapes on every DOF of each model.
    dofs : {"all", "stations"}
        ``all``: the translations of the common nodes and the DOFs of the common payloads, weighted by A's mass
        matrix there; ``stations``: the accelerometer axes of A (unweighted), the few DOFs a test measures.

    Returns
    -------
    ndarray, shape (n_a, n_b)
    """
    from cemsim.errors import CemsimError
    from cemsim.modal import mac

    da, db = structure_a.definition, structure_b.definition
    if dofs == "stations":
        if not da.accelerometers:
            raise CemsimError(f"{da.name}: no accelerometers for a station MAC")
        rows_b = np.zeros((len(da.accelerometers), structure_b.ndof))
        for k, st in enumerate(da.accelerometers):
            for n, w in st.points:
                node = da.aliases.get(n, n)
                if db.aliases.get(node, node) not in db.node_names:
                    raise CemsimError(f"{db.name} has no node {node!r} (accelerometer {st.index} of {da.name})")
                rows_b[k, structure_b.node_dofs(db.aliases.get(node, node))] += w * np.asarray(st.direction, float)
        return mac(_station_rows(structure_a) @ phi_a, rows_b @ phi_b)
    if dofs != "all":
        raise CemsimError(f"dofs must be 'all' or 'stations', not {dofs!r}")
    common = [n for n in da.node_names if n in set(db.node_names)]
    if len(common) < 2:
        raise CemsimError(f"{da.name} and {db.name} share {len(common)} node names: no MAC between them")
    ia = np.concatenate([structure_a.node_dofs(n) for n in common])
    ib = np.concatenate([structure_b.node_dofs(n) for n in common])
    shared = [p.name for p in da.payloads if p.name in {q.name for q in db.payloads}]
    if shared:
        ia = np.concatenate([ia] + [structure_a.payload_dofs(n) for n in shared])
        ib = np.concatenate([ib] + [structure_b.payload_dofs(n) for n in shared])
    weight = structure_a.M.tocsr()[ia][:, ia]
    return mac(np.asarray(phi_a)[ia], np.asarray(phi_b)[ib], weight)


def plot_mac(matrix, out="mac.png", row_labels=None, col_labels=None, title="MAC", row_title="modes A",
             col_title="modes B", annotate_from=0.1):
    """A MAC matrix as a heat map (0 white, 1 dark), each cell >= ``annotate_from`` printed with two digits, the
    best match of each row outlined.

    Parameters
    ----------
    matrix : ndarray, shape (n_a, n_b)
    out : str or path
    row_labels, col_labels : sequence of str, optional
        Mode labels (e.g. "7  1.706 Hz  first torsion").
    title, row_title, col_title : str

    Returns
    -------
    Path
    """
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    m = np.asarray(matrix, float)
    n_a, n_b = m.shape
    size = 5.0 + 0.22 * max(n_a, n_b)
    fig, ax = plt.subplots(figsize=(size + 3.2, size + 1.2))
    image = ax.imshow(m, cmap="Blues", vmin=0.0, vmax=1.0, origin="upper", interpolation="nearest")
    font = max(4.5, min(8.0, 200.0 / max(n_a, n_b)))
    for i in range(n_a):
        for j in range(n_b):
            if m[i, j] >= annotate_from:
                ax.text(j, i, f"{m[i, j]:.2f}"[1:] if m[i, j] < 0.995 else "1", ha="center", va="center",
                        fontsize=font, color="white" if m[i, j] > 0.6 else "black")
        j = int(np.argmax(m[i]))
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="C3", lw=1.0))
    ax.set_xticks(range(n_b))
    ax.set_yticks(range(n_a))
    ax.set_xticklabels(col_labels if col_labels is not None else range(1, n_b + 1), rotation=90, fontsize=font + 0.5)
    ax.set_yticklabels(row_labels if row_labels is not None else range(1, n_a + 1), fontsize=font + 0.5)
    ax.set_xlabel(col_title)
    ax.set_ylabel(row_title)
    ax.set_title(title, fontsize=10)
    ax.set_xticks(np.arange(-0.5, n_b, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, n_a, 1), minor=True)
    ax.grid(which="minor", color="0.85", lw=0.4)
    ax.tick_params(which="minor", length=0)
    bar = fig.colorbar(image, ax=ax, fraction=0.035, pad=0.02)
    bar.set_label("MAC")
    fig.tight_layout()
    return _save(plt, fig, out, dpi=130)
