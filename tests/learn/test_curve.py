"""fieldste/learn/curve.py: the learning-curve figure of a run folder (title, units, short series, stages)."""

from __future__ import annotations

import csv
import json

import pytest

pytest.importorskip("matplotlib")

from fieldste.learn.curve import (  # noqa: E402
    curve_title,
    empty_panel_note,
    learning_curve_figure,
    read_metrics,
    stage_boundaries,
    write_learning_curve,
)

KEYS = ["episodes", "env_steps", "updates", "episode/success_rate", "episode/travel_m", "episode/return",
        "train/critic_loss", "train/alpha", "reward/intrinsic"]
HEADER = {"kind": "fieldste-train", "env": "fieldste/configs/lab.yaml", "env_name": "lab", "variant": "cig-sac",
          "seed": 2, "curiosity": True, "train_config": {"bc_weight": 5.0, "bc_updates": 800},
          "resumes": [{"episodes": 2500}]}


def _run(folder, rows, header=HEADER):
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, KEYS)
        w.writeheader()
        w.writerows(rows)
    if header is not None:
        (folder / "header.json").write_text(json.dumps(header))
    return folder / "metrics.csv"


def _rows(n=40):
    rows = []
    for i in range(1, n + 1):
        u = max(0, i - 6) * 40                    # the warm-up: no update in the first 6 rows
        rows.append({"episodes": 100 * i, "env_steps": 3000 * i, "updates": u,
                     "episode/success_rate": min(1.0, 0.6 + 0.01 * i), "episode/travel_m": 30 - 0.2 * i,
                     "episode/return": -10 + 0.5 * i, "train/critic_loss": "" if u == 0 else 5 / (1 + 0.1 * i),
                     "train/alpha": "" if u == 0 else 0.2 / (1 + 0.05 * i),
                     "reward/intrinsic": "" if u == 0 else 1 / (1 + 0.1 * i)})
    return rows


def _figure(csv_path):
    m = read_metrics(csv_path)
    header = json.loads((csv_path.parent / "header.json").read_text()) if (csv_path.parent / "header.json").is_file() \
        else {}
    return learning_curve_figure(m, header, csv_path.parent.name)


def test_the_title_names_the_run_the_variant_and_the_env(tmp_path):
    fig = _figure(_run(tmp_path / "cig-sac-lab-demo", _rows()))
    assert fig._suptitle.get_text() == "learning curve of run cig-sac-lab-demo: cig-sac on env lab, seed 2"
    assert curve_title("r", {}) == "learning curve of run r (no header.json: variant and env unknown)"
    src = {"variant": "cig-sac", "env": "lab", "episodes": 9000, "path": "runs/train/stage1/checkpoint.pt"}
    assert curve_title("r", dict(HEADER, init_from=src)).endswith(
        "; started from the networks of a cig-sac run on lab (9000 episodes, stage1)")


def test_success_is_drawn_in_percent(tmp_path):
    fig = _figure(_run(tmp_path / "r", _rows()))
    ax = fig.axes[0]
    assert "%" in ax.get_title()
    (line,) = [ln for ln in ax.lines if len(ln.get_xdata()) > 2]
    ys = list(line.get_ydata())
    assert ys[0] == pytest.approx(61.0) and ys[-1] == pytest.approx(100.0)
    lo, hi = ax.get_ylim()
    assert lo <= 0.0 and 100.0 <= hi <= 105.0


def test_a_one_point_series_is_drawn_with_a_marker_and_whole_episode_ticks(tmp_path):
    row = {"episodes": 8, "env_steps": 512, "updates": 0, "episode/success_rate": 1, "episode/travel_m": 9.8,
           "episode/return": 11.8}
    fig = _figure(_run(tmp_path / "one", [row]))
    fig.canvas.draw()
    for ax in fig.axes[:3]:
        (line,) = ax.lines
        assert list(line.get_xdata()) == [8] and line.get_marker() == "o" and line.get_markersize() > 0
        x0, x1 = ax.get_xlim()
        assert x0 < 8 < x1 and x0 + x1 == pytest.approx(16.0)       # the point in the middle
        assert all(float(t).is_integer() for t in ax.get_xticks())
    assert fig.axes[0].lines[0].get_ydata()[0] == pytest.approx(100.0)
    for ax in fig.axes[3:]:          # no value: says why, with no stray ticks
        assert ax.texts and not ax.lines and len(ax.get_xticks()) == 0
    assert fig.axes[5].texts[0].get_text() == "no values yet"          # a curious variant, still in its warm-up


def test_the_stage_boundaries_of_the_metrics_and_header_are_marked_on_every_panel(tmp_path):
    csv_path = _run(tmp_path / "r", _rows())
    m = read_metrics(csv_path)
    assert stage_boundaries(m, HEADER) == [(700.0, "updates start"), (2500.0, "resumed"),
                                           (2600.0, "cloning decay ends")]
    fig = _figure(csv_path)
    for ax in fig.axes:
        vlines = sorted(ln.get_xdata()[0] for ln in ax.lines if ln.get_linestyle() == "--")
        assert vlines == [700.0, 2500.0, 2600.0]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["updates start (episode 700)", "resumed (episode 2,500)", "cloning decay ends (episode 2,600)"]


def test_no_stage_is_invented(tmp_path):
    rows = [dict(r, updates=1000 + 10 * i) for i, r in enumerate(_rows(5))]   # updating from the first row
    m = read_metrics(_run(tmp_path / "r", rows))
    assert stage_boundaries(m, {"train_config": {"bc_weight": 0.0, "bc_updates": 800}}) == []
    assert stage_boundaries(m, {"resumes": [{"episodes": 100}, {"episodes": 9999}]}) == []   # outside the rows
    assert stage_boundaries(m, {}) == []
    assert not _figure(_run(tmp_path / "s", rows, header=None)).legends


def test_write_learning_curve_reads_the_header_beside_the_metrics(tmp_path):
    csv_path = _run(tmp_path / "run-a", _rows(8))
    png = write_learning_curve(csv_path, tmp_path / "run-a" / "learning_curve.png")
    assert png is not None and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert empty_panel_note("reward/intrinsic", curiosity=True) == "no values yet"
    assert empty_panel_note("reward/intrinsic", curiosity=False) == "no curiosity in this variant"


def test_a_series_of_three_rows_is_a_line_without_markers(tmp_path):
    fig = _figure(_run(tmp_path / "r", _rows(3)))
    (line,) = fig.axes[0].lines
    assert len(line.get_xdata()) == 3 and line.get_marker() in (None, "None", "", " ")


def test_the_stage_legend_sits_below_the_panels_inside_the_figure(tmp_path):
    fig = _figure(_run(tmp_path / "r", _rows()))
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legend = fig.legends[0].get_window_extent(renderer)
    page = fig.bbox
    assert page.x0 <= legend.x0 and legend.x1 <= page.x1 and page.y0 <= legend.y0
    for ax in fig.axes:
        box = ax.get_tightbbox(renderer)
        assert not legend.overlaps(box) and box.x0 >= page.x0 - 1 and box.x1 <= page.x1 + 1


def test_a_run_without_a_metrics_row_still_gets_a_learning_curve_that_says_so(tmp_path):
    """``fieldste train`` always writes learning_curve.png: before the first row it is a note, not nothing."""
    from fieldste.learn.curve import write_learning_curve
    csv = tmp_path / "run" / "metrics.csv"
    csv.parent.mkdir()
    csv.write_text("episodes,env_steps,updates,wall_s\n")
    png = write_learning_curve(csv, tmp_path / "run" / "learning_curve.png")
    assert png is not None and png.stat().st_size > 0
