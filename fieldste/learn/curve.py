"""The learning-curve PNG of a run folder, drawn from metrics.csv with matplotlib (Agg) when it is installed;
without matplotlib the PNG is skipped and a note says so (matplotlib is not a dependency of fieldste)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Dict, List, Optional

PANELS = (("episode/success_rate", "success rate (last 100)"), ("episode/travel_m", "travel of successes (m)"),
          ("episode/return", "return (last 100)"), ("train/critic_loss", "critic loss"),
          ("train/alpha", "alpha"), ("reward/intrinsic", "intrinsic reward (raw)"))


def empty_panel_note(key: str) -> str:
    """What a panel without values says: the sac and ig-sac variants have no curiosity, so no intrinsic reward;
    the training losses start only after the warm-up."""
    return "no curiosity in this variant" if key.startswith("reward/intrinsic") else "no values yet"


def read_metrics(path: str | Path) -> Dict[str, List[Optional[float]]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    keys = rows[0].keys() if rows else []
    return {k: [float(r[k]) if r[k] not in ("", None) else None for r in rows] for k in keys}


def _episodes_label(x: float, _pos=None) -> str:
    """An episode tick: 1,000 and more in thousands ("12k", "2.5k"), so long runs' labels never run together."""
    return f"{x / 1000:g}k" if abs(x) >= 1000 else f"{x:g}"


def write_learning_curve(csv_path: str | Path, png_path: str | Path) -> Optional[Path]:
    """The PNG path, or None (with no file written) when matplotlib is missing or there are no rows yet."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        from matplotlib import pyplot as plt
        from matplotlib.ticker import FuncFormatter, MaxNLocator
    except ImportError:
        note = Path(png_path).with_suffix(".txt")
        note.write_text("learning_curve.png skipped: matplotlib is not installed (pip install matplotlib); "
                        "the numbers are in metrics.csv\n")
        return None
    m = read_metrics(csv_path) if Path(csv_path).is_file() else {}
    if not m.get("episodes"):
        return None
    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    x = m["episodes"]
    for ax, (key, title) in zip(axes.ravel(), PANELS):
        pts = [(a, b) for a, b in zip(x, m.get(key, [])) if b is not None]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1.2)
        else:
            ax.text(0.5, 0.5, empty_panel_note(key), ha="center", va="center", transform=ax.transAxes,
                    fontsize=9, color="0.4")
            ax.set_xticks([])
            ax.set_yticks([])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("episodes", fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6, integer=True))
        ax.xaxis.set_major_formatter(FuncFormatter(_episodes_label))
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = Path(png_path).with_name(Path(png_path).name + ".tmp.png")
    fig.savefig(tmp, dpi=80, bbox_inches="tight", pad_inches=0.1)    # tight: a last tick label at the edge stays whole
    plt.close(fig)
    tmp.replace(png_path)
    return Path(png_path)
