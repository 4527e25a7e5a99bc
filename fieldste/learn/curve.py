"""The learning-curve PNG of a run folder, drawn from metrics.csv with matplotlib (Agg) when it is installed;
without matplotlib the PNG is skipped and a note says so (matplotlib is not a dependency of fieldste).

The figure's title names the run (its folder), the variant and the env, from the run's ``header.json`` beside
metrics.csv; success is in % like every other figure and table; a series of one or two rows is drawn with markers
(a line needs two points); the stage boundaries the run's metrics and header show are dashed vertical lines on
every panel (:func:`stage_boundaries`: the first update, where the warm-up's demonstrations end; the end of the
behaviour-cloning decay; each resume)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

PANELS = (("episode/success_rate", "success rate (%, last 100)"), ("episode/travel_m", "travel of successes (m)"),
          ("episode/return", "return (last 100)"), ("train/critic_loss", "critic loss"),
          ("train/alpha", "alpha"), ("reward/intrinsic", "intrinsic reward (raw)"))
PERCENT_KEYS = ("episode/success_rate",)
"""Panels whose metric is a fraction in metrics.csv, drawn in %."""
MARKERS_BELOW = 3
"""A series with fewer points than this is drawn with markers too (one point is no line)."""
STAGE_STYLES = {"updates start": "C2", "cloning decay ends": "C4", "resumed": "0.35"}


def empty_panel_note(key: str, curiosity: Optional[bool] = None) -> str:
    """What a panel without values says: the sac and ig-sac variants have no curiosity, so no intrinsic reward
    (``curiosity``: the run header's; None: unknown, taken as none); the training losses, and a curious variant's
    intrinsic reward, start only after the warm-up."""
    if key.startswith("reward/intrinsic") and not curiosity:
        return "no curiosity in this variant"
    return "no values yet"


def read_metrics(path: str | Path) -> Dict[str, List[Optional[float]]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    keys = rows[0].keys() if rows else []
    return {k: [float(r[k]) if r[k] not in ("", None) else None for r in rows] for k in keys}


def read_header(run_dir: str | Path) -> Dict[str, Any]:
    """The run's ``header.json`` (empty when missing or unreadable: the curve is drawn without it)."""
    p = Path(run_dir) / "header.json"
    try:
        head = json.loads(p.read_text())
    except (OSError, ValueError):
        return {}
    return head if isinstance(head, dict) else {}


def _episodes_label(x: float, _pos=None) -> str:
    """An episode tick: 1,000 and more in thousands ("12k", "2.5k"), so long runs' labels never run together."""
    return f"{x / 1000:g}k" if abs(x) >= 1000 else f"{x:g}"


def curve_title(run_name: str, header: Dict[str, Any]) -> str:
    """``learning curve of run NAME: cig-sac on env lab, seed 2`` (and where it started from, if another run's
    networks)."""
    text = f"learning curve of run {run_name}"
    if header:
        env = header.get("env_name") or header.get("env") or "?"
        text += f": {header.get('variant', '?')} on env {env}, seed {header.get('seed', '?')}"
        src = header.get("init_from")
        if isinstance(src, dict):
            text += (f"; started from the networks of a {src.get('variant', '?')} run on {src.get('env', '?')} "
                     f"({src.get('episodes', '?')} episodes, {Path(str(src.get('path', '?'))).parent.name})")
    else:
        text += " (no header.json: variant and env unknown)"
    return text


def stage_boundaries(m: Dict[str, List[Optional[float]]], header: Dict[str, Any]) -> List[Tuple[float, str]]:
    """(episodes, what) of each stage boundary the metrics and the header show, in episode order: ``updates
    start`` (the first row with updates after rows without: the warm-up's demonstrations end and the actor
    learns), ``cloning decay ends`` (the first row at or past the config's ``bc_updates``, when it clones) and
    ``resumed`` (each resume of the run, from header.json)."""
    x = m.get("episodes") or []
    upd = m.get("updates") or []
    out: List[Tuple[float, str]] = []
    rows = [(e, u) for e, u in zip(x, upd) if e is not None and u is not None]
    if rows and rows[0][1] == 0:
        first = next((e for e, u in rows if u > 0), None)
        if first is not None:
            out.append((float(first), "updates start"))
    tc = header.get("train_config") if isinstance(header.get("train_config"), dict) else {}
    bc_updates, bc_weight = tc.get("bc_updates"), tc.get("bc_weight")
    if bc_weight and bc_updates and rows and rows[0][1] < bc_updates:
        end = next((e for e, u in rows if u >= bc_updates), None)
        if end is not None:
            out.append((float(end), "cloning decay ends"))
    lo, hi = (min(e for e, _ in rows), max(e for e, _ in rows)) if rows else (None, None)
    for r in header.get("resumes") or []:
        e = r.get("episodes") if isinstance(r, dict) else None
        if isinstance(e, (int, float)) and lo is not None and lo < e <= hi:
            out.append((float(e), "resumed"))
    return sorted(out)


def learning_curve_figure(m: Dict[str, List[Optional[float]]], header: Dict[str, Any], run_name: str):
    """The matplotlib Figure (its own Agg canvas, no pyplot) of metrics ``m`` (see :func:`read_metrics`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, MaxNLocator
    fig = Figure(figsize=(12, 6.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    x = m["episodes"]
    stages = stage_boundaries(m, header)
    for ax, (key, title) in zip(axes.ravel(), PANELS):
        scale = 100.0 if key in PERCENT_KEYS else 1.0
        pts = [(a, b * scale) for a, b in zip(x, m.get(key, [])) if a is not None and b is not None]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1.2, color="C0",
                    marker="o" if len(pts) < MARKERS_BELOW else None, ms=5)
            if key in PERCENT_KEYS:
                ax.set_ylim(-3.0, 103.0)
            if len({p[0] for p in pts}) == 1:        # one episode count: whole-number ticks around it
                e0 = pts[0][0]
                ax.set_xlim(max(0.0, e0 - max(1.0, 0.5 * e0)), e0 + max(1.0, 0.5 * e0))
            ax.xaxis.set_major_locator(MaxNLocator(nbins=6, integer=True))
            ax.xaxis.set_major_formatter(FuncFormatter(_episodes_label))
            for e, what in stages:
                ax.axvline(e, ls="--", lw=1.0, color=STAGE_STYLES.get(what, "0.5"), zorder=0,
                           label=f"{what} (episode {e:,.0f})")
        else:
            ax.text(0.5, 0.5, empty_panel_note(key, header.get("curiosity")), ha="center", va="center",
                    transform=ax.transAxes, fontsize=9, color="0.4")
            ax.set_xticks([])
            ax.set_yticks([])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("episodes", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(curve_title(run_name, header), fontsize=11)
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8, frameon=False,
                   title="stage boundaries (dashed)", title_fontsize=8)
    fig.tight_layout(rect=(0, 0.07 if handles else 0, 1, 0.96))
    return fig


def write_learning_curve(csv_path: str | Path, png_path: str | Path,
                         header: Optional[Dict[str, Any]] = None) -> Optional[Path]:
    """The PNG path, or None (with no file written) when matplotlib is missing. Before the first metrics row the
    figure says so. ``header``: the run's header (default: ``header.json`` beside ``csv_path``)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        note = Path(png_path).with_suffix(".txt")
        note.write_text("learning_curve.png skipped: matplotlib is not installed (pip install matplotlib); "
                        "the numbers are in metrics.csv\n")
        return None
    m = read_metrics(csv_path) if Path(csv_path).is_file() else {}
    run_dir = Path(csv_path).resolve().parent
    if m.get("episodes"):
        fig = learning_curve_figure(m, read_header(run_dir) if header is None else header, run_dir.name)
    else:
        fig = _no_rows_figure(run_dir.name)
    tmp = Path(png_path).with_name(Path(png_path).name + ".tmp.png")
    fig.savefig(tmp, dpi=80, bbox_inches="tight", pad_inches=0.1)    # tight: a last tick label at the edge stays whole
    tmp.replace(png_path)
    return Path(png_path)


def _no_rows_figure(name: str):
    """The learning curve of a run that has no metrics row yet (no episode has ended): a note, not empty axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6, 2))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.axis("off")
    ax.text(0.5, 0.5, f"{name}: no metrics row yet (no episode has ended);\nthe curve appears with the first row",
            ha="center", va="center")
    return fig
