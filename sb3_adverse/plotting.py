"""Pictures of flights in the style of the thesis's Fig. 20: the map, the path as arrowheads pointing along the
UAV's heading, coloured by time (light early, dark late: a loop shows as overlapping colours), the start as a
green square, the number of visits on every cell the UAV passed more than once, the goal as a red dot, where a
shield intervened, and the movers (magenta squares with a white arrowhead along their heading) where they are at
the last step drawn. :func:`flight_title` names the agent and the outcome (reached, crashed, truncated, steps)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display is needed or expected
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.markers import MarkerStyle  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402

from sb3_adverse.flights import Flight  # noqa: E402

FIGURE_FORMATS = (".png", ".gif")

#: An arrowhead pointing up (north): a narrow triangle with a notched back, so that its tip shows the heading at
#: every one of the 8 angles (an equilateral triangle turned by 45 degrees has no tip to read).
ARROW = np.array([(0.0, 1.0), (-0.55, -0.75), (0.0, -0.4), (0.55, -0.75), (0.0, 1.0)])


def heading_marker(heading: int) -> MarkerStyle:
    """The arrowhead of ``heading`` (0 north, then 45 degrees clockwise per step), as a marker."""
    angle = -np.pi / 4 * heading  # clockwise on the page
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return MarkerStyle(MplPath(ARROW @ rotation.T, closed=True))


def outcome(flight: Flight) -> str:
    """``"reached"``, ``"crashed"``, ``"truncated"`` or ``"unfinished"`` (stopped by ``fly``'s ``max_steps``)."""
    if flight.success:
        return "reached"
    if flight.collisions:
        return "crashed"
    return "truncated" if flight.truncated else "unfinished"


def flight_title(agent: str, flight: Flight) -> str:
    """``"<agent>: reached in 42 steps, 30.1 cells"`` (or crashed / truncated after N steps)."""
    verb = "in" if flight.success else "after"
    return f"{agent}: {outcome(flight)} {verb} {flight.steps} steps, {flight.path_length:.0f} cells"


def revisits(flight: Flight, upto: int | None = None) -> dict[tuple[int, int], int]:
    """How many times the UAV arrived on each cell it was on more than once (the start counts as one visit),
    over the first ``upto`` steps; rotations in place are not visits."""
    end = flight.steps if upto is None else min(upto, flight.steps)
    counts: dict[tuple[int, int], int] = {}
    previous = None
    for cell in flight.positions[: end + 1]:
        cell = tuple(cell)
        if cell != previous:
            counts[cell] = counts.get(cell, 0) + 1
        previous = cell
    return {cell: n for cell, n in counts.items() if n > 1}


def draw_flight(ax: plt.Axes, flight: Flight, upto: int | None = None, title: str | None = None) -> None:
    """Draw ``flight`` (its first ``upto`` steps) on ``ax``."""
    end = flight.steps if upto is None else min(upto, flight.steps)
    ax.imshow(flight.grid, cmap="Greys", vmin=0, vmax=1.25, origin="upper")
    rows = [p[0] for p in flight.positions[: end + 1]]
    cols = [p[1] for p in flight.positions[: end + 1]]
    ax.plot(cols, rows, color="#9ab8f0", linewidth=1, zorder=1)
    colours = plt.get_cmap("viridis_r")
    # One arrowhead per cell left (and the last), pointing along the heading it left in: heading h is 45 h
    # degrees clockwise from north (up). Rotations in place would otherwise pile up into stars. The colour is
    # the step (light yellow at the start, dark blue at the end), so a loop overlaps colours.
    for i in range(end + 1):
        if i == end or flight.positions[i + 1] != flight.positions[i]:
            colour = colours(0.15 + 0.85 * i / max(flight.steps, 1))
            marker = heading_marker(flight.headings[i])
            ax.plot(cols[i], rows[i], marker=marker, color=colour, markersize=8, linestyle="", zorder=3)
    ax.plot(
        cols[0],
        rows[0],
        marker="s",
        markersize=10,
        markerfacecolor="none",
        markeredgecolor="#1a9a1a",
        markeredgewidth=2,
        linestyle="",
        zorder=4,
        label="start",
    )
    height, width = flight.grid.shape
    for (row, col), n in revisits(flight, end).items():
        ax.annotate(
            str(n),
            (col, row),
            # Up and right of the cell, but inside the frame on its last column and first row.
            xytext=(-10 if col == width - 1 else 4, -10 if row == 0 else 4),
            textcoords="offset points",
            fontsize=6,
            color="#b00000",
            fontweight="bold",
            zorder=6,
        )
    marks = [flight.positions[step] for step in flight.interventions if step <= end]
    if marks:
        ax.scatter(
            [p[1] for p in marks],
            [p[0] for p in marks],
            s=90,
            facecolors="none",
            edgecolors="#ff9600",
            linewidths=2,
            zorder=4,
            label=f"shield intervened ({len(marks)})",
        )
    crashes = [flight.positions[step] for step in flight.collisions if step <= end]
    if crashes:
        ax.scatter(
            [p[1] for p in crashes], [p[0] for p in crashes], marker="x", s=80, color="red", zorder=5, label="collision"
        )
    if flight.goal is not None:
        ax.scatter([flight.goal[1]], [flight.goal[0]], s=80, color="#dc1e1e", zorder=2, label="goal")
    movers = flight.movers[end] if end < len(flight.movers) else []
    for k, (row, col, heading) in enumerate(movers):
        label = f"movers ({len(movers)})" if k == 0 else None
        ax.plot(col, row, marker="s", color="#c828c8", markersize=8, linestyle="", zorder=2, label=label)
        ax.plot(col, row, marker=heading_marker(heading), color="white", markersize=5, linestyle="", zorder=2)
    ax.set(xlim=(-0.5, width - 0.5), ylim=(height - 0.5, -0.5), xticks=[], yticks=[])
    if title:
        ax.set_title(title, fontsize=9)
    # Below the map, not over its cells.
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=3, fontsize=6, frameon=False)


def save_flight(flight: Flight, path: str | Path, title: str | None = None, fps: int = 8) -> Path:
    """Write ``flight`` as a still (``.png``) or an animation of every step (``.gif``)."""
    path = Path(path)
    if path.suffix.lower() not in FIGURE_FORMATS:
        raise ValueError(f"out must end in one of {FIGURE_FORMATS}, got {str(path)!r}")
    fig, ax = plt.subplots(figsize=(5, 5))
    try:
        if path.suffix.lower() == ".png":
            draw_flight(ax, flight, title=title)
            fig.tight_layout()
            fig.savefig(path, dpi=120)
        else:

            def frame(step: int) -> None:
                ax.clear()
                at = f"step {step} of {flight.steps}"
                draw_flight(ax, flight, upto=step, title=f"{title}\n{at}" if title else at)

            FuncAnimation(fig, frame, frames=flight.steps + 1).save(path, writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return path


def save_flights(flights: dict[str, Flight], path: str | Path, columns: int = 3) -> Path:
    """Several flights side by side in one PNG, each titled by its key and its outcome."""
    rows = -(-len(flights) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.3 * rows), squeeze=False)
    for ax, (title, flight) in zip(axes.flat, flights.items()):
        draw_flight(ax, flight, title=flight_title(title, flight).replace(": ", "\n", 1))
    for ax in list(axes.flat)[len(flights) :]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
