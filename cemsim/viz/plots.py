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

    out = Path(out)
    try:
        check_image_path(out)
        fig.savefig(out, dpi=dpi)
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
            key = (definition.aliases.get(st.node, st.node), tuple(np.round(st.direction, 6)))
            stations.setdefault(key, {}).setdefault(kind, []).append(st.index)
    colours = {"TA": "#c00000", "T": "red", "A": "blue"}
    labels = {side: [], plan: []}
    for (node, direction), kinds in stations.items():
        p = xyz[index[node]]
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
    points = ([xyz[index[definition.aliases.get(st.node, st.node)]] for st in definition.thrusters]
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
