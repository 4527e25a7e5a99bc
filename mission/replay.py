"""``fieldste replay LOG``: rebuild the particle filter from a mission log and check it reaches the logged estimate.

The header holds the env config, the plume parameters the filter assumed and the filter seed; the ``measurement``
records hold, in order, every (x, y, z) the filter was given. The filter's random stream is consumed only by its
updates, so feeding the same measurements with the same seed reproduces every estimate exactly (on the same
numpy). The same reconstruction is how ``fieldste mission --resume`` restores an interrupted mission.

``--png FILE`` draws the mission from its log (:func:`mission_figure`, the same figure ``fieldste demo`` writes):
real missions too; the true plume and source only where the log holds the simulated truth. A log with no
measurement has nothing to replay: :class:`NothingToReplay`, exit status 1.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from fieldste.config import EnvConfig, from_dict
from fieldste.filter import Estimate, ParticleFilter, PlumeParams
from fieldste.scenarios import Scenario
from mission.config import policy_label
from mission.log import LogContents, LogError, read_log
from mission.plot import MissionFigure


class NothingToReplay(ValueError):
    """The log holds no measurement: there is no estimate to recompute."""


def filter_seed(seed: int) -> List[int]:
    """The filter's seed sequence for a mission seed (logged in the header)."""
    return [int(seed), 1]


def plume_params(plume: Dict[str, float]) -> PlumeParams:
    """``{tau_s, D_m2_s, V_m_s, chi_deg}`` -> one environment's :class:`PlumeParams`."""
    return PlumeParams(np.array([plume["tau_s"]], float), np.array([plume["D_m2_s"]], float),
                       np.array([plume["V_m_s"]], float), np.array([math.radians(plume["chi_deg"])], float))


def make_filter(env: EnvConfig, plume: Dict[str, float], seed_seq: Sequence[int]) -> ParticleFilter:
    return ParticleFilter(env, plume_params(plume), np.random.default_rng(list(seed_seq)))


def _finite(rec: Dict[str, Any], key: str, where: str) -> float:
    """``rec[key]`` as a finite float, or a :class:`LogError` naming the record and the field."""
    if key not in rec:
        raise LogError(f"{where} has no field {key!r}")
    v = rec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise LogError(f"{where}: field {key!r} is {v!r}, expected a finite number")
    return float(v)


def measurements(log: LogContents) -> List[Tuple[float, float, float]]:
    """The (x_m, y_m, z_mg_m3) the filter was given, in order (checked to be numbered 1, 2, ...)."""
    out = []
    for rec in log.of("measurement"):
        n = rec.get("n")
        if n != len(out) + 1:
            raise LogError(f"{log.path}: measurement records out of order: got n={n!r}, expected {len(out) + 1}")
        where = f"{log.path}: measurement {len(out) + 1}"
        out.append(tuple(_finite(rec, k, where) for k in ("x_m", "y_m", "z_mg_m3")))  # type: ignore[misc]
    return out


class _Fields:
    """Turns a KeyError / TypeError / IndexError / bare ValueError met while reading a log's records into a
    :class:`LogError` naming the log and what was being done (a valid-JSON log that misses a field or holds a
    wrong type: a clear error, no traceback)."""

    def __init__(self, path: Any, doing: str):
        self.path, self.doing = path, doing

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind, exc, tb) -> bool:
        if exc is None or isinstance(exc, (LogError, NothingToReplay)):
            return False
        from fieldste.config import ConfigError
        if isinstance(exc, ConfigError):
            raise LogError(f"{self.path}: cannot {self.doing}: the header's config is not valid: {exc}") from None
        if isinstance(exc, (KeyError, TypeError, IndexError, ValueError, AttributeError)):
            raise LogError(f"{self.path}: cannot {self.doing}: a record lacks a field or has the wrong type "
                           f"({type(exc).__name__}: {str(exc)[:200]})") from None
        return False


def filter_from_log(log: LogContents) -> Tuple[EnvConfig, ParticleFilter, List[Tuple[float, float, float]]]:
    """A fresh filter as the header describes it, and the logged measurements (not yet applied)."""
    h = log.header
    env = from_dict(EnvConfig, h["env"])
    pf = make_filter(env, h["plume"], h["filter_seed"])
    return env, pf, measurements(log)


@dataclass(frozen=True)
class ReplayReport:
    n_measurements: int
    replayed_xyq: Optional[Tuple[float, float, float]]
    replayed_std_xy_m: Optional[float]
    logged_xyq: Optional[Tuple[float, float, float]]
    logged_std_xy_m: Optional[float]
    max_abs_diff: Optional[float]
    match: bool
    finished: bool
    truncated: bool

    def text(self) -> str:
        def f(v):
            return "-" if v is None else "(" + ", ".join(f"{x:.4f}" for x in v) + ")"

        def std(v):
            return "-" if v is None else f"{float(v):.4f} m"
        diff = "-" if self.max_abs_diff is None else f"{self.max_abs_diff:.3g}"
        lines = [f"measurements replayed: {self.n_measurements}",
                 f"replayed estimate x, y, q: {f(self.replayed_xyq)}  std_xy {std(self.replayed_std_xy_m)}",
                 f"logged estimate   x, y, q: {f(self.logged_xyq)}  std_xy {std(self.logged_std_xy_m)}",
                 f"max abs difference: {diff}",
                 f"mission finished: {self.finished}" + ("  (last line truncated)" if self.truncated else ""),
                 "MATCH" if self.match else "MISMATCH"]
        return "\n".join(lines)


def _logged_estimate(log: LogContents) -> Tuple[Optional[Tuple[float, float, float]], Optional[float]]:
    res = log.last("result")
    if res is not None and res.get("estimate_xyq") is not None:
        return tuple(res["estimate_xyq"]), res.get("std_xy_m")  # type: ignore[return-value]
    flt = log.last("filter")
    if flt is not None:
        return tuple(flt["mean_xyq"]), flt.get("std_xy_m")  # type: ignore[return-value]
    return None, None


def replay_filter(log: LogContents) -> Tuple[EnvConfig, ParticleFilter, List[Tuple[float, float, float]],
                                              Optional[Estimate]]:
    """The filter rebuilt from the log with every logged measurement applied, and its last estimate.
    Raises :class:`NothingToReplay` when the log holds no measurement."""
    env, pf, meas = filter_from_log(log)
    if not meas:
        raise NothingToReplay(f"{log.path}: no measurement in the log, nothing to replay (the mission stopped "
                              f"before its first reading)")
    est: Optional[Estimate] = None
    for x, y, z in meas:
        est = pf.update(x, y, z)
    return env, pf, meas, est


def replay(path: str, tol: float = 1e-9, log: Optional[LogContents] = None) -> ReplayReport:
    """Recompute the estimate from the log's measurements; ``match`` if it equals the logged one within
    ``tol`` (relative to the value's scale). Raises :class:`NothingToReplay` for a log without measurements."""
    log = read_log(path) if log is None else log
    env, pf, meas, est = replay_filter(log)
    logged, logged_std = _logged_estimate(log)
    rep_xyq = None if est is None else tuple(est.mean_xyq)
    diff = None
    match = rep_xyq is None and logged is None
    if rep_xyq is not None and logged is not None:
        diff = max(abs(a - b) for a, b in zip(rep_xyq, logged))
        scale = max(1.0, max(abs(b) for b in logged))
        match = diff <= tol * scale
    return ReplayReport(len(meas), rep_xyq, None if est is None else est.std_xy_m,  # type: ignore[arg-type]
                        logged, logged_std, diff, match, log.finished, log.truncated)


def true_scenario(log: LogContents) -> Optional[Scenario]:
    """The simulated truth the header records (``truth.scenario``), or None (a real mission)."""
    truth = log.header.get("truth")
    if not isinstance(truth, dict) or truth.get("scenario") is None:
        return None
    sc = truth["scenario"]
    return Scenario.from_mapping(json.loads(sc) if isinstance(sc, str) else sc, f"{log.path}: header truth")


def _title(log: LogContents) -> str:
    h = log.header
    cfg = h.get("config") if isinstance(h.get("config"), dict) else {}
    pol = h.get("policy") if isinstance(h.get("policy"), dict) else {}
    env = h.get("env", {}).get("name") if isinstance(h.get("env"), dict) else None
    res = log.last("result")
    if res is None:
        outcome = "unfinished (no result record)"
    else:
        outcome = str(res.get("reason", "?"))
        if res.get("success") is not None:
            outcome += ", success" if res.get("success") else ", no success"
        if res.get("error_m") is not None:
            outcome += f", error {float(res['error_m']):.2f} m"
        if res.get("steps") is not None:
            outcome += f", {res['steps']} steps"
        if res.get("travel_m") is not None:
            outcome += f", {float(res['travel_m']):.1f} m travelled"
    kind = h.get("driver_kind") or cfg.get("drivers", {}).get("kind", "?")
    return (f"{h.get('robot_id', '?')}: env {env or cfg.get('env', '?')}, seed {h.get('seed', '?')}, policy "
            f"{policy_label(pol.get('name', '?'), pol.get('model_path'))}, {kind} drivers: {outcome}")


def mission_figure(log: LogContents, pf: Optional[ParticleFilter] = None,
                   plume_range_mg_m3: Optional[Tuple[float, float]] = None) -> MissionFigure:
    """The figure of a mission from its log; ``pf`` (the mission's own filter, else rebuilt from the log)
    gives the final particles."""
    if pf is None:
        env, pf, _, _ = replay_filter(log)
    else:
        env = from_dict(EnvConfig, log.header["env"])
    traj = tuple((float(m["x_m"]), float(m["y_m"])) for m in log.of("measurement"))
    est = pf.estimate()
    res = log.last("result")
    cov = None
    if res is not None and res.get("cov") is not None:
        cov = np.asarray(res["cov"], float)[:2, :2]
    sc = true_scenario(log)
    return MissionFigure(area_m=(float(env.area_m[0]), float(env.area_m[1])), trajectory_xy_m=traj,
                         title=_title(log), particles_xyq=np.asarray(pf.particles), weights=np.asarray(pf.weights),
                         estimate_xy_m=(float(est.mean_xyq[0]), float(est.mean_xyq[1])), cov_xy_m2=cov,
                         source_xy_m=None if sc is None else sc.source_xy_m,
                         concentration=None if sc is None else sc.concentration,
                         plume_range_mg_m3=plume_range_mg_m3, success_radius_m=env.success_radius_m,
                         wind_m_s_deg=None if sc is None else (sc.V_m_s, sc.chi_deg))


def run_cli(args: Any) -> int:
    from fieldste.config import ConfigError
    from mission.plot import require_matplotlib, save_mission_png
    if not args.tol >= 0:
        raise ConfigError(f"--tol must be >= 0, got {args.tol}")
    rng = getattr(args, "plume_range", None)
    if rng is not None and not (0 < rng[0] < rng[1] < math.inf):
        raise ConfigError(f"--plume-range LO HI must be 0 < LO < HI (mg/m^3; the colour scale is logarithmic), got "
                          f"{rng[0]:g} {rng[1]:g}")
    if getattr(args, "png", None):
        require_matplotlib()
    log = read_log(args.log)
    try:
        with _Fields(args.log, "replay"):
            rep = replay(args.log, tol=args.tol, log=log)
            text = rep.text()
    except NothingToReplay as exc:
        print(f"fieldste replay: {exc}", file=sys.stderr)
        return 1
    print(text)
    if getattr(args, "png", None):
        with _Fields(args.log, "draw the mission"):
            fig = mission_figure(log, plume_range_mg_m3=None if rng is None else tuple(rng))
        p = save_mission_png(fig, args.png)
        print(f"figure written to {p}")
    return 0 if rep.match else 1
