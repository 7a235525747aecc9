"""cpf animate and the mission plots on a small synthesized run folder (fast: no FMU)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.animate import AnimateOptions, animate_run, kept_rows, load_frames
from cosim.plots_mission import body_to_ned, path_points

VEHICLES = ("auv1", "auv2")
ROWS = 41          # t = 0, 0.5, ..., 20 s
STEP = 0.5


def _vehicle_columns(i: int, t: np.ndarray, mission: bool) -> dict[str, np.ndarray]:
    """auv<i> on the line east of y = 10 i, heading 30 deg, 2 m to starboard of its path, rolled and pitched."""
    psi, cross = math.radians(30.0), 2.0
    roll, pitch, yaw = 0.1 + 0 * t, -0.05 + 0 * t, psi + 0.2 * np.sin(t)
    gamma = t.copy()
    pd = np.array([gamma * math.cos(psi), 10.0 * i + gamma * math.sin(psi), 5.0 + 0 * t])
    p = pd + cross * np.array([-math.sin(psi) + 0 * t, math.cos(psi) + 0 * t, 0 * t])
    R = [body_to_ned(roll[k], pitch[k], yaw[k], np.eye(3)) for k in range(len(t))]   # columns: R e_j
    e = np.array([np.linalg.solve(R[k], p[:, k] - pd[:, k]) for k in range(len(t))]).T   # e = R^T (p - p_d)
    cols = {"gamma": gamma, "x": p[0], "y": p[1], "z": p[2], "roll": roll, "pitch": pitch, "yaw": yaw,
            "e_x": e[0], "e_y": e[1], "e_z": e[2], "e_norm": np.linalg.norm(e, axis=0)}
    if mission:
        cols.update(cross_track=cross + 0 * t, path_leg=(t >= 10.0).astype(float),
                    x_nav=p[0] + 0.3 * np.sin(3 * t), y_nav=p[1], z_nav=p[2])
    return cols


def make_run(folder: Path, mission: bool = True) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(ROWS) * STEP
    cols = {"time": t}
    for i, v in enumerate(VEHICLES):
        cols.update({f"{v}.{k}": c for k, c in _vehicle_columns(i, t, mission).items()})
    names = list(cols)
    rows = np.column_stack([cols[n] for n in names])
    (folder / "results.csv").write_text(",".join(names) + "\n" + "\n".join(",".join(repr(float(x)) for x in r)
                                                                             for r in rows) + "\n")
    # auv1 -> auv2 delivered at 2.0 s and 9.0 s; auv2 -> auv1 dropped; one delivered at the end
    (folder / "network.csv").write_text(
        "send_time,src,dst,value,status,delivery_time,cause\n"
        "1.0,auv1,auv2,1.0,delivered,2.0,\n1.0,auv2,auv1,1.0,dropped,,loss\n"
        "8.0,auv1,auv2,8.0,delivered,9.0,\n19.5,auv2,auv1,19.5,delivered,20.0,\n")
    (folder / "run.json").write_text(json.dumps({"vehicles": list(VEHICLES), "step": STEP}))
    (folder / "summary.json").write_text(json.dumps({"transient": 5.0}))
    return folder


def test_path_points_recover_the_path_from_position_attitude_and_body_frame_error(tmp_path):
    from cosim.plots import _load
    cols, _ = _load(make_run(tmp_path / "run"))
    t = cols["time"]
    pd = path_points(cols, "auv2")
    assert np.allclose(pd, [t * math.cos(math.radians(30)), 10.0 + t * math.sin(math.radians(30)), 5.0 + 0 * t])


def test_kept_rows_are_every_nth_and_the_last():
    assert kept_rows(41, 4) == list(range(0, 41, 4))
    assert kept_rows(41, 3) == list(range(0, 40, 3)) + [40]
    assert kept_rows(1, 5) == [0]


def test_links_are_drawn_for_a_few_frames_after_each_delivery(tmp_path):
    fr = load_frames(make_run(tmp_path / "run"), AnimateOptions(every=2, link_frames=3))
    assert len(fr.time) == 21 and fr.time[1] == 1.0
    with_link = [k for k, links in enumerate(fr.links) if links]
    assert with_link == [2, 3, 4, 9, 10, 11, 20]   # delivered at 2.0 s, 9.0 s, 20.0 s; the drop never
    assert fr.links[3] == {("auv1", "auv2")} and fr.links[20] == {("auv2", "auv1")}


@pytest.mark.parametrize("view, every, frames", [("top", 4, 11), ("3d", 3, 15)])
def test_animate_writes_a_gif_with_one_frame_per_kept_row(tmp_path, view, every, frames):
    from PIL import Image
    run = make_run(tmp_path / "run")
    out = animate_run(run, AnimateOptions(view=view, every=every, fps=5, dpi=40))
    assert out == run / "animation.gif"
    with Image.open(out) as gif:
        assert gif.n_frames == frames
        assert gif.info["duration"] == 200   # ms per frame at 5 fps


def test_animate_decimates_to_at_most_max_frames(tmp_path):
    from PIL import Image
    out = animate_run(make_run(tmp_path / "run"), AnimateOptions(max_frames=6, out=tmp_path / "a.gif", dpi=30))
    with Image.open(out) as gif:
        assert gif.n_frames == 6   # every ceil(40 / 5) = 8 rows: 0, 8, ..., 40


def test_animate_refuses_what_it_cannot_write(tmp_path, monkeypatch):
    run = make_run(tmp_path / "run")
    with pytest.raises(ValueError, match="expected a .gif or .mp4"):
        animate_run(run, AnimateOptions(out=tmp_path / "a.png"))
    monkeypatch.setattr("shutil.which", lambda name: None)
    with pytest.raises(ValueError, match="MP4 needs ffmpeg"):
        animate_run(run, AnimateOptions(out=tmp_path / "a.mp4"))
    with pytest.raises(ValueError, match="view"):
        AnimateOptions(view="side")
    with pytest.raises(FileNotFoundError):
        animate_run(tmp_path / "nothing")


def test_cpf_animate_command(tmp_path):
    run = make_run(tmp_path / "run")
    out = tmp_path / "fleet.gif"
    done = subprocess.run([sys.executable, "-m", "cosim.cli", "animate", str(run), "--out", str(out), "--every", "10",
                           "--fps", "4"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(out) and out.stat().st_size > 0
    bad = subprocess.run([sys.executable, "-m", "cosim.cli", "animate", str(tmp_path / "none")],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "no results to animate" in bad.stderr


def test_plot_draws_the_mission_figures_only_for_mission_runs(tmp_path):
    from cosim.plots import plot_run
    names = {p.name for p in plot_run(make_run(tmp_path / "mission"))}
    assert names == {"trajectories.png", "cross_track.png", "formation.png", "navigation.png", "coordination.png"}
    names = {p.name for p in plot_run(make_run(tmp_path / "paper-like", mission=False))}
    assert names == {"trajectories.png", "coordination.png"}
