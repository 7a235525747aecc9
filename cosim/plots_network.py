"""network.png of a channel run: every packet on every directed link against time, by fate.

One row per link (src -> dst); a marker at each packet's transmission time (tx_time), its shape
and colour the cause in network.csv ("" delivered, out-of-range, noise, collision, half-duplex,
loss, schedule); a thin line from transmission to delivery for the delivered ones. Drawn only
when network.csv has the channel's columns (cause, tx_time, ...).
"""
from __future__ import annotations

import csv
from pathlib import Path

# cause -> (label, marker, colour)
STYLE = {
    "": ("delivered", "o", "tab:green"),
    "out-of-range": ("out of range", "x", "tab:gray"),
    "noise": ("noise", "v", "tab:purple"),
    "collision": ("collision", "X", "tab:red"),
    "half-duplex": ("half-duplex", "s", "tab:orange"),
    "loss": ("loss", "d", "tab:brown"),
    "schedule": ("schedule", "|", "tab:blue"),
}


def has_channel_columns(network_csv: Path) -> bool:
    if not network_csv.is_file():
        return False
    with network_csv.open() as f:
        header = f.readline().strip().split(",")
    return "cause" in header and "tx_time" in header


def read_packets(network_csv: Path) -> list[dict]:
    with network_csv.open(newline="") as f:
        return list(csv.DictReader(f))


def plot_network(out_dir: Path, path: Path | None = None, title: str | None = None) -> Path | None:
    """Draw network.png from out_dir/network.csv (None when it has no channel columns)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    net = out_dir / "network.csv"
    if not has_channel_columns(net):
        return None
    rows = read_packets(net)
    links = sorted({(r["src"], r["dst"]) for r in rows})
    row_of = {lk: i for i, lk in enumerate(links)}
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(links) + 1.8))
    for cause, (label, marker, colour) in STYLE.items():
        mine = [r for r in rows if r["cause"] == cause]
        if not mine:
            continue
        t = [float(r["tx_time"] or r["send_time"]) for r in mine]
        y = [row_of[(r["src"], r["dst"])] for r in mine]
        ax.scatter(t, y, marker=marker, color=colour, s=22, label=f"{label} ({len(mine)})", zorder=3)
        if cause == "":
            for r, yy in zip(mine, y):
                ax.plot([float(r["tx_time"]), float(r["delivery_time"])], [yy, yy], color=colour,
                        linewidth=0.8, alpha=0.5, zorder=2)
    ax.set_yticks(range(len(links)), [f"{a} -> {b}" for a, b in links])
    ax.set_ylim(-0.7, len(links) - 0.3)
    ax.set_xlabel("transmission time [s] (line: until delivery)")
    ax.set_title("Packets by link and fate" + (f" ({title})" if title else ""))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=4, fontsize=8)
    ax.grid(axis="x", alpha=0.3)
    path = path or out_dir / "network.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
