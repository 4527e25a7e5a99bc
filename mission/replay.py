"""``fieldste replay LOG``: rebuild the particle filter from a mission log and check it reaches the logged estimate.

The header holds the env config, the plume parameters the filter assumed and the filter seed; the ``measurement``
records hold, in order, every (x, y, z) the filter was given. The filter's random stream is consumed only by its
updates, so feeding the same measurements with the same seed reproduces every estimate exactly (on the same
numpy). The same reconstruction is how ``fieldste mission --resume`` restores an interrupted mission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from fieldste.config import EnvConfig, from_dict
from fieldste.filter import Estimate, ParticleFilter, PlumeParams
from mission.log import LogContents, read_log


def filter_seed(seed: int) -> List[int]:
    """The filter's seed sequence for a mission seed (logged in the header)."""
    return [int(seed), 1]


def plume_params(plume: Dict[str, float]) -> PlumeParams:
    """``{tau_s, D_m2_s, V_m_s, chi_deg}`` -> one environment's :class:`PlumeParams`."""
    return PlumeParams(np.array([plume["tau_s"]], float), np.array([plume["D_m2_s"]], float),
                       np.array([plume["V_m_s"]], float), np.array([math.radians(plume["chi_deg"])], float))


def make_filter(env: EnvConfig, plume: Dict[str, float], seed_seq: Sequence[int]) -> ParticleFilter:
    return ParticleFilter(env, plume_params(plume), np.random.default_rng(list(seed_seq)))


def measurements(log: LogContents) -> List[Tuple[float, float, float]]:
    """The (x_m, y_m, z_mg_m3) the filter was given, in order (checked to be numbered 1, 2, ...)."""
    out = []
    for rec in log.of("measurement"):
        n = rec.get("n")
        if n != len(out) + 1:
            raise ValueError(f"{log.path}: measurement records out of order: got n={n}, expected {len(out) + 1}")
        out.append((float(rec["x_m"]), float(rec["y_m"]), float(rec["z_mg_m3"])))
    return out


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
        lines = [f"measurements replayed: {self.n_measurements}",
                 f"replayed estimate x, y, q: {f(self.replayed_xyq)}  std_xy {self.replayed_std_xy_m}",
                 f"logged estimate   x, y, q: {f(self.logged_xyq)}  std_xy {self.logged_std_xy_m}",
                 f"max abs difference: {self.max_abs_diff}",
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


def replay(path: str, tol: float = 1e-9) -> ReplayReport:
    """Recompute the estimate from the log's measurements; ``match`` if it equals the logged one within
    ``tol`` (relative to the value's scale)."""
    log = read_log(path)
    env, pf, meas = filter_from_log(log)
    est: Optional[Estimate] = None
    for x, y, z in meas:
        est = pf.update(x, y, z)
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


def run_cli(args: Any) -> int:
    rep = replay(args.log, tol=args.tol)
    print(rep.text())
    return 0 if rep.match else 1
