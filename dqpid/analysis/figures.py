"""The report's figures (PNG): tracking, gains with depth, path and pose, learning, tables.

matplotlib is imported inside the functions (so `import dqpid.analysis.report` stays light) and
used without pyplot: each figure is a `Figure` on its own Agg canvas, so nothing global changes
and no display is needed. Every axis carries its quantity and unit; set points are drawn as
steps (the value in force during each tick, which ends at the sample's time).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from dqpid.analysis.report import ReportData

DOF_LABELS = {"v_x": ("Forward velocity $v_x$", "$v_x$ [m/s]"),
              "v_y": ("Lateral velocity $v_y$", "$v_y$ [m/s]"),
              "v_z": ("Climb rate $v_z$", "$v_z$ [m/s]"),
              "w_x": ("Roll rate $\\omega_x$", "$\\omega_x$ [rad/s]"),
              "w_y": ("Pitch rate $\\omega_y$", "$\\omega_y$ [rad/s]"),
              "w_z": ("Yaw rate $\\omega_z$", "$\\omega_z$ [rad/s]")}
GAIN_NAMES = ("$k_p$", "$k_i$", "$k_d$")
TI_GAIN_NAMES = ("$k_p$", "$T_i$")  # agent.gain_param "ti": the integral time, in s
CAPTIONS = {
    "tracking.png": "Controlled variables against their set points: filtered measurement (what "
                    "the PID and the learner see) and raw measurement.",
    "gains.png": "Gains of each DOF over time, with the depth of the table they came from "
                 "(right axis) and the refinement events. Gains are in the controller's units: "
                 "k_p is PID output per unit of error, k_i per unit of error·s (a T_i, with "
                 "agent.gain_param = \"ti\", is the integral time in s).",
    "pose.png": "The robot's path in the plane and its heading over time (for the quadrotor "
                "also its altitude and attitude).",
    "learning.png": "Reward and exploration probability ε per learning step (simulated time "
                    "on the top axis), with the plant changes.",
    "tables.png": "Tables and state centroids of the learner's tree per learning step "
                  "(simulated time on the top axis), with the plant changes.",
}
DPI = 110


def _new_figure(title: str, rows: int, cols: int = 1, height: float = 6.5,
                width: float = 10.0) -> tuple[Figure, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    fig.suptitle(title, fontsize=11)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def plot_tracking(data: ReportData, path: Path) -> Path:
    a = data.arrays
    dofs = data.scenario.dofs  # one panel per tuned DOF
    fig, axes = _new_figure(f"Tracking - {data.title}", len(dofs), height=3.25 * len(dofs))
    for d, name in enumerate(dofs):
        ax: Axes = axes[d, 0]
        title, unit = DOF_LABELS[name]
        ax.plot(a["t_s"], a["y_raw"][:, d], color="tab:orange", lw=0.7, alpha=0.6,
                label="raw measurement")
        ax.plot(a["t_s"], a["y_filt"][:, d], color="tab:blue", lw=1.5, label="filtered")
        ax.plot(a["t_s"], a["ref"][:, d], "k--", lw=1.2, drawstyle="steps-pre", label="set point")
        _mark_plant_changes(ax, data)
        ax.set(title=title, ylabel=unit)
    _figure_legend(fig)  # below the panels: a legend inside one covers some set point
    axes[-1, 0].set_xlabel("simulated time [s]")
    return _save(fig, path)


def _mark_plant_changes(ax: Axes, data: ReportData, per_step: bool = False) -> None:
    """A dotted line at each of the scenario's plant changes (what the learner must adapt to);
    `per_step`: on an axis of learning steps instead of simulated time."""
    step_s = data.scenario.step_s
    t = data.arrays["t_s"]
    end = float(t[-1]) if len(t) else 0.0
    if data.autotune_s and not per_step:  # learning steps start after the prefix
        ax.axvspan(0.0, data.autotune_s, color="tab:olive", alpha=0.15, lw=0,
                   label="relay autotune (no learning)")
    for change in data.scenario.plant.changes:
        at_s = change.t_s + data.autotune_s  # changes count in learning time
        if at_s > end:  # the run ended before it (e.g. --steps): nothing to mark
            continue
        x = at_s / step_s - 1.0 if per_step else at_s
        ax.axvline(x, color="tab:purple", lw=1.4, ls=":",
                   label=f"plant change: {change.kind} {change.value_text}")


def _time_on_top(ax: Axes, data: ReportData) -> None:
    """Simulated time above an axis of learning steps (step k ends at (k + 1) * step length),
    so these figures line up with the tracking and gains figures."""
    step_s = data.scenario.step_s

    def to_time(k: Any) -> Any:
        return (k + 1.0) * step_s

    def to_step(t: Any) -> Any:
        return t / step_s - 1.0

    top = ax.secondary_xaxis("top", functions=(to_time, to_step))
    top.set_xlabel("simulated time [s]", fontsize=9)


def _figure_legend(fig: Figure) -> None:
    """One legend for every panel of `fig` (and twin axes), each label once, below them."""
    handles: dict[str, Any] = {}
    for ax in fig.axes:  # a panel may lack another's entries
        more, more_labels = ax.get_legend_handles_labels()
        handles.update(zip(more_labels, more, strict=True))
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center",
               ncol=min(len(handles), 5), fontsize=9)


def _learners_of(dof: int, n_learners: int, n_dof: int) -> list[int]:
    """Sub-learners whose gains include DOF `dof` (per-DOF trees, or one joint tree)."""
    return [dof] if n_learners == n_dof else list(range(n_learners))


def plot_gains(data: ReportData, path: Path) -> Path:
    from matplotlib.ticker import MaxNLocator

    a = data.arrays
    dofs = data.scenario.dofs
    g = a["gains"].shape[1] // len(dofs) if a["gains"].ndim == 2 else 0
    names = TI_GAIN_NAMES if data.scenario.agent.gain_param == "ti" else GAIN_NAMES
    fig, axes = _new_figure(f"Gains and discretization depth - {data.title}", len(dofs),
                            height=3.5 * len(dofs))
    top = np.nanmax(data.dof_depth) if np.any(np.isfinite(data.dof_depth)) else 1.0
    for d, name in enumerate(dofs):
        ax: Axes = axes[d, 0]
        twin = ax.twinx()
        # The depth is drawn first and shaded, so the gains stay readable on top of it.
        twin.fill_between(a["t_s"], data.dof_depth[:, d], step="pre", color="0.5", alpha=0.18,
                          lw=0, label="table depth (right axis)")
        twin.set(ylabel="table depth (1 = root)", ylim=(0, top + 0.5))
        twin.yaxis.set_major_locator(MaxNLocator(integer=True))
        for j in range(g):
            ax.plot(a["t_s"], a["gains"][:, d * g + j], lw=1.3, drawstyle="steps-pre",
                    label=names[j])
        learners = _learners_of(d, data.steps.depth.shape[1], len(dofs))
        # A zoom makes a finer table (one level deeper); a move recentres one at its depth.
        labelled: set[str] = set()
        for e in data.refinements:
            if e["learner"] not in learners:
                continue
            zoom = e["kind"] == "zoom"
            label = ("new finer table (zoom)" if zoom else
                     "new table recentred at its depth (move)")
            ax.axvline(e["t_s"], color="tab:red" if zoom else "tab:orange", lw=1.0,
                       ls="--" if zoom else ":", alpha=0.7,
                       label=None if label in labelled else label)
            labelled.add(label)
        _mark_plant_changes(ax, data)
        ax.set_zorder(twin.get_zorder() + 1)  # gains above the shading, axes stay transparent
        ax.patch.set_visible(False)
        form = "PID" if g == 3 else "PI"
        ax.set(title=f"{DOF_LABELS[name][0]}: {form} gains", ylabel="gain value")
        ax.set_ylim(bottom=0)  # gains are >= 0: a zoomed axis made a small drop look like a fall
    _figure_legend(fig)
    axes[-1, 0].set_xlabel("simulated time [s]")
    return _save(fig, path)


def plot_pose(data: ReportData, path: Path) -> Path:
    a = data.arrays
    pose, t = a["pose"], a["t_s"]
    flying = data.scenario.plant.kind == "quadrotor"  # its altitude and attitude matter too
    fig, axes = _new_figure(f"Path and pose - {data.title}", 2 if flying else 1, 2,
                            height=9.0 if flying else 5.0)
    ax: Axes = axes[0, 0]
    ax.plot(pose[:, 0], pose[:, 1], color="0.75", lw=0.8)
    # Coloured by time: a path that circles over itself stays readable.
    dots = ax.scatter(pose[:, 0], pose[:, 1], c=t, s=3, cmap="viridis", zorder=2,
                      label="path (coloured by time)")
    fig.colorbar(dots, ax=ax, label="simulated time [s]", shrink=0.8)
    ax.plot(pose[0, 0], pose[0, 1], "o", color="tab:green", ms=8, zorder=3, label="start")
    ax.plot(pose[-1, 0], pose[-1, 1], "X", color="tab:red", ms=9, zorder=3, label="end")
    ax.set(title="Path in the plane (world frame)", xlabel="x [m]", ylabel="y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(t, np.unwrap(pose[:, 3]), color="tab:blue", lw=1.5, label="yaw (unwrapped)")
    dt = data.scenario.timing.control_dt_s
    ax.plot(t, pose[0, 3] + np.cumsum(a["ref"][:, 1]) * dt, "k--", lw=1.0,
            label="yaw if $\\omega_z$ followed its set point")
    ax.set(title="Heading over time", xlabel="simulated time [s]", ylabel="yaw [rad]")
    ax.legend(fontsize=8)
    if flying:
        ax = axes[1, 0]
        ax.plot(t, pose[:, 2], color="tab:blue", lw=1.5, label="altitude")
        ax.axhline(data.scenario.plant.hover_z_m, color="k", ls="--", lw=1.0,
                   label="hover set point")
        _mark_plant_changes(ax, data)
        ax.set(title="Altitude over time", xlabel="simulated time [s]", ylabel="z [m]")
        ax.legend(fontsize=8)
        _plot_attitude(axes[1, 1], t, pose, data)
    return _save(fig, path)


def _plot_attitude(ax: Axes, t: Any, pose: Any, data: ReportData) -> None:
    """Roll and pitch: the quadrotor tilts to accelerate (pitch) and to hold its lateral
    speed at zero (roll)."""
    ax.set(title="Attitude over time", xlabel="simulated time [s]", ylabel="angle [deg]")
    if pose.shape[1] < 6 or not np.any(np.isfinite(pose[:, 4:6])):
        ax.text(0.5, 0.5, "no attitude in the recording (made before it was sent)",
                ha="center", va="center", transform=ax.transAxes, color="0.4")
        return
    ax.plot(t, np.degrees(pose[:, 5]), color="tab:blue", lw=1.0, label="pitch")
    ax.plot(t, np.degrees(pose[:, 4]), color="tab:orange", lw=1.0, label="roll")
    _mark_plant_changes(ax, data)
    low, high = ax.get_ylim()
    ax.set_ylim(low, high + 0.3 * (high - low))  # room above the peaks for the legend
    ax.legend(fontsize=8, loc="upper left", ncol=3)


def _learner_names(n: int, dofs: tuple[str, ...]) -> list[str]:
    return [f"learner {dofs[i]}" for i in range(n)] if n == len(dofs) else (
        ["joint learner"] if n == 1 else [f"learner {i}" for i in range(n)])


def _per_learner(ax: Axes, x: Any, values: Any, names: list[str], marker: str = "",
                 drawstyle: str = "default") -> None:
    if not np.any(np.isfinite(values)):
        ax.text(0.5, 0.5, "no AgentStatus in the recording (fixed gains?)", ha="center",
                va="center", transform=ax.transAxes, color="0.4")
        return
    for i, name in enumerate(names):
        ax.plot(x, values[:, i], lw=1.0, marker=marker, ms=2.5, drawstyle=drawstyle, label=name)
    ax.legend(fontsize=8, loc="best")


def plot_learning(data: ReportData, path: Path) -> Path:
    s = data.steps
    x = np.arange(len(s.t_s))
    names = _learner_names(s.reward.shape[1], data.scenario.dofs)
    fig, axes = _new_figure(f"Learning - {data.title}", 2)
    for ax in axes.flat:
        _mark_plant_changes(ax, data, per_step=True)
    _per_learner(axes[0, 0], x, s.reward, names, marker=".")
    axes[0, 0].set(title="Reward per learning step", ylabel="reward [-]")
    _per_learner(axes[1, 0], x, s.epsilon, names)
    axes[1, 0].set(title="Exploration", ylabel="ε [probability]", xlabel="learning step")
    _time_on_top(axes[0, 0], data)
    return _save(fig, path)


def plot_tables(data: ReportData, path: Path) -> Path:
    from matplotlib.ticker import MaxNLocator

    s = data.steps
    x = np.arange(len(s.t_s))
    names = _learner_names(s.tables.shape[1], data.scenario.dofs)
    fig, axes = _new_figure(f"Incremental discretization - {data.title}", 2)
    for ax, values, what in ((axes[0, 0], s.tables, "tables"),
                             (axes[1, 0], s.centroids, "state centroids")):
        _mark_plant_changes(ax, data, per_step=True)
        _per_learner(ax, x, values, names, drawstyle="steps-post")
        if values.shape[1] > 1 and np.any(np.isfinite(values)):
            ax.plot(x, values.sum(axis=1), "k", lw=1.8, drawstyle="steps-post",
                    label="all learners")
            ax.legend(fontsize=8, loc="best")
        ax.set(title=f"{what.capitalize()} per learning step", ylabel=f"{what} [count]")
        ax.set_ylim(bottom=0)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    axes[1, 0].set_xlabel("learning step")
    _time_on_top(axes[0, 0], data)
    return _save(fig, path)


PLOTS: dict[str, Callable[[ReportData, Path], Path]] = {
    "tracking.png": plot_tracking, "gains.png": plot_gains, "pose.png": plot_pose,
    "learning.png": plot_learning, "tables.png": plot_tables,
}


def write_figures(data: ReportData, folder: Path, suffix: str = "") -> list[Path]:
    """Every figure of the report as a PNG in `folder`, in page order; `suffix` goes before
    the extension (a fleet's report: "-plant1")."""
    return [plot(data, folder / f"{Path(name).stem}{suffix}.png") for name, plot in PLOTS.items()]
