"""Mission figures of a run folder, drawn only when the run has their columns (cosim/plots.py calls
mission_plots): trajectories.png (from above, any path family, instead of the helix figure),
cross_track.png (the cross-track error per vehicle, leg by leg, and its largest
value on each leg after the transient), formation.png (the formation's shape: the along- and
cross-track offsets between vehicles over time, and top-view snapshots), navigation.png (the
navigation estimate's error against the true position, when the run navigates on fixes)."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

Columns = Mapping[str, np.ndarray]


def body_to_ned(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray, v: Sequence[np.ndarray]) -> np.ndarray:
    """R(roll, pitch, yaw) v for rows of ZYX Euler angles (the FMUs' roll, pitch, yaw outputs): (3, N)."""
    cf, sf, ct, st, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    x, y, z = v
    return np.array([cp * ct * x + (cp * st * sf - sp * cf) * y + (cp * st * cf + sp * sf) * z,
                     sp * ct * x + (sp * st * sf + cp * cf) * y + (sp * st * cf - cp * sf) * z,
                     -st * x + ct * sf * y + ct * cf * z])


def path_points(cols: Columns, vehicle: str) -> np.ndarray | None:
    """p_d(gamma(t)) of a vehicle, (3, N) NED m: its true position less the PF error e = R^T (p - p_d)
    turned back into NED, so any path family is drawn from the outputs alone (None: not recorded)."""
    need = [f"{vehicle}.{c}" for c in ("x", "y", "z", "roll", "pitch", "yaw", "e_x", "e_y", "e_z")]
    if not all(c in cols for c in need):
        return None
    x, y, z, roll, pitch, yaw, ex, ey, ez = (cols[c] for c in need)
    return np.array([x, y, z]) - body_to_ned(roll, pitch, yaw, (ex, ey, ez))


def has_mission(cols: Columns, vehicles: Sequence[str]) -> bool:
    return any(f"{v}.cross_track" in cols for v in vehicles)


def run_transient(out_dir: Path) -> float:
    """The run's transient (summary.json), 0 when unknown."""
    import json
    summary = Path(out_dir) / "summary.json"
    try:
        return float(json.loads(summary.read_text()).get("transient", 0.0))
    except (OSError, ValueError, TypeError):
        return 0.0


def _trajectories(plt, cols: Columns, vehicles: Sequence[str], path: Path) -> Path:
    """Top view of the fleet (paths dashed: p_d(gamma(t)) from the outputs) and the depths over time."""
    t = cols["time"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 6), gridspec_kw={"width_ratios": [2, 1]})
    for i, v in enumerate(vehicles):
        colour = f"C{i}"
        ax1.plot(cols[f"{v}.y"], cols[f"{v}.x"], color=colour, linewidth=1.0, label=v)
        pd = path_points(cols, v)
        if pd is not None:
            ax1.plot(pd[1], pd[0], "--", color=colour, linewidth=0.7)
            ax2.plot(t, pd[2], "--", color=colour, linewidth=0.7)
        ax1.plot(cols[f"{v}.y"][0], cols[f"{v}.x"][0], "o", color=colour)
        ax1.plot(cols[f"{v}.y"][-1], cols[f"{v}.x"][-1], "^", color=colour)
        ax2.plot(t, cols[f"{v}.z"], color=colour, linewidth=1.0)
    for frac in (0.25, 0.5, 0.75, 1.0):   # the formation at four instants
        j = int(frac * (len(t) - 1))
        ax1.plot([cols[f"{v}.y"][j] for v in vehicles], [cols[f"{v}.x"][j] for v in vehicles], "k:", linewidth=0.8)
    ax1.set_xlabel("east y [m]")
    ax1.set_ylabel("north x [m]")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.set_title("Trajectories from above (dashed: paths; o start, ^ end; dotted: the formation)")
    ax1.legend(fontsize="small")
    ax2.invert_yaxis()
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("depth z [m] (dashed: the path's)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cross_track(plt, cols: Columns, vehicles: Sequence[str], transient: float, path: Path) -> Path:
    t = cols["time"]
    shown = [v for v in vehicles if f"{v}.cross_track" in cols]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7))
    width = 0.8 / max(len(shown), 1)
    for i, v in enumerate(shown):
        ct = cols[f"{v}.cross_track"]
        leg = cols.get(f"{v}.path_leg", np.zeros_like(ct))
        ax1.plot(t, ct, color=f"C{i}", linewidth=0.9, label=v)
        changes = np.flatnonzero(np.diff(leg) != 0) + 1
        ax1.plot(t[changes], ct[changes], "|", color=f"C{i}", markersize=10)   # where a new leg starts
        after = t >= transient
        legs = np.unique(leg[after]).astype(int) if after.any() else np.array([], dtype=int)
        worst = [np.max(np.abs(ct[after & (leg == g)])) for g in legs]
        ax2.bar(legs + (i - (len(shown) - 1) / 2) * width, worst, width=width, color=f"C{i}", label=v)
    ax1.axhline(0.0, color="k", linewidth=0.5)
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("cross-track error [m]")
    ax1.set_title("Cross-track error (positive: starboard of the path; | a new leg)")
    ax1.legend(fontsize="small")
    ax2.set_xlabel("leg (path_leg: lawnmower leg or turn, spline segment)")
    ax2.set_ylabel(f"max |cross-track| after {transient:g} s [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _formation(plt, cols: Columns, vehicles: Sequence[str], path: Path) -> Path:
    """Along-track: gamma_i - gamma_first (m of the reference path for the arc-length families);
    cross-track: each vehicle's offset from its own path; snapshots of the fleet from above."""
    t, first = cols["time"], vehicles[0]
    fig = plt.figure(figsize=(11, 6.5))
    ax1, ax2, ax3 = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 3), fig.add_subplot(1, 2, 2)
    for i, v in enumerate(vehicles):
        if v != first:
            ax1.plot(t, cols[f"{v}.gamma"] - cols[f"{first}.gamma"], color=f"C{i}", label=f"{v} - {first}")
        if f"{v}.cross_track" in cols:
            ax2.plot(t, cols[f"{v}.cross_track"], color=f"C{i}", label=v)
        ax3.plot(cols[f"{v}.y"], cols[f"{v}.x"], color=f"C{i}", linewidth=0.6, alpha=0.5)
    ax1.set_ylabel("along: gamma_i - gamma_1")
    ax1.set_title("Formation: along- and cross-track offsets")
    ax1.legend(fontsize="small")
    ax2.set_ylabel("cross-track from own path [m]")
    ax2.set_xlabel("time [s]")
    for frac in np.linspace(0.0, 1.0, 7):   # the formation's shape at 7 instants
        j = int(frac * (len(t) - 1))
        ax3.plot([cols[f"{v}.y"][j] for v in vehicles], [cols[f"{v}.x"][j] for v in vehicles], "k.-",
                 linewidth=0.8, markersize=5)
        ax3.annotate(f"{t[j]:.0f} s", (cols[f"{first}.y"][j], cols[f"{first}.x"][j]), fontsize="x-small")
    ax3.set_xlabel("east y [m]")
    ax3.set_ylabel("north x [m]")
    ax3.set_aspect("equal", adjustable="datalim")
    ax3.set_title("Top view: the fleet at 7 instants")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def navigation_error(cols: Columns, vehicle: str) -> np.ndarray | None:
    """Horizontal distance between the navigation estimate and the true position, m (None: no estimate)."""
    if f"{vehicle}.x_nav" not in cols:
        return None
    return np.hypot(cols[f"{vehicle}.x_nav"] - cols[f"{vehicle}.x"], cols[f"{vehicle}.y_nav"] - cols[f"{vehicle}.y"])


def _navigation(plt, cols: Columns, vehicles: Sequence[str], path: Path) -> Path:
    t = cols["time"]
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, v in enumerate(vehicles):
        err = navigation_error(cols, v)
        if err is not None:
            ax.plot(t, err, color=f"C{i}", linewidth=0.8, label=f"{v} (rms {np.sqrt(np.mean(err ** 2)):.2f} m)")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("|p_nav - p| horizontal [m]")
    ax.set_title("Navigation error: fixes with noise, dead reckoning between them")
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def mission_plots(plt, cols: Columns, meta: Mapping, vehicles: Sequence[str], out_dir: Path,
                  transient: float = 0.0) -> list[Path]:
    """The mission figures this run has columns for (none for the paper's runs)."""
    if not has_mission(cols, vehicles):
        return []
    out = [_trajectories(plt, cols, vehicles, out_dir / "trajectories.png"),
           _cross_track(plt, cols, vehicles, transient, out_dir / "cross_track.png"),
           _formation(plt, cols, vehicles, out_dir / "formation.png")]
    if any(np.any(navigation_error(cols, v) > 0) for v in vehicles if navigation_error(cols, v) is not None):
        out.append(_navigation(plt, cols, vehicles, out_dir / "navigation.png"))
    return out
