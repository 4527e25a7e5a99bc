"""A PNG of a mission without matplotlib: a numpy RGB raster written with zlib and the PNG chunk format.

The picture (:func:`mission_picture`): the true plume (if known) as a log-scaled heat map, the final belief as
particles (white), the trajectory (orange line, a dot at each reading), the start (cyan square), the true source
(green ring) and the estimate (magenta cross, with a ring of radius std_xy).
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np

Color = Tuple[int, int, int]
WHITE: Color = (255, 255, 255)
ORANGE: Color = (255, 150, 30)
GREEN: Color = (40, 230, 70)
MAGENTA: Color = (255, 40, 220)
CYAN: Color = (40, 220, 255)
BACKGROUND: Color = (20, 20, 30)
_RAMP = np.array([(20, 20, 30), (40, 30, 110), (30, 110, 160), (60, 170, 120), (210, 210, 60), (250, 250, 200)],
                 float)


def png_bytes(rgb: np.ndarray) -> bytes:
    """An 8-bit RGB PNG of ``rgb (H, W, 3) uint8``: signature, IHDR, one zlib IDAT (filter 0 rows), IEND."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) array, got shape {rgb.shape}")
    h, w, _ = rgb.shape

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(png_bytes(rgb))
    return p


def colormap(v: np.ndarray) -> np.ndarray:
    """Values in [0, 1] -> RGB uint8 along a dark-blue-green-yellow ramp."""
    v = np.clip(np.nan_to_num(v, nan=0.0), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(v.astype(int), len(_RAMP) - 2)
    f = (v - i)[..., None]
    return (_RAMP[i] * (1 - f) + _RAMP[i + 1] * f).astype(np.uint8)


class Canvas:
    """An RGB raster over the area ``[0, W] x [0, H]`` (metres), y up."""

    def __init__(self, area_m: Sequence[float], px_per_m: float = 60.0, margin_px: int = 10):
        self.w_m, self.h_m = float(area_m[0]), float(area_m[1])
        self.s = float(px_per_m)
        self.m = int(margin_px)
        self.wp = int(round(self.w_m * self.s)) + 2 * self.m
        self.hp = int(round(self.h_m * self.s)) + 2 * self.m
        self.rgb = np.zeros((self.hp, self.wp, 3), np.uint8)
        self.rgb[:] = BACKGROUND

    def px(self, x_m: float, y_m: float) -> Tuple[int, int]:
        """(column, row) of a point."""
        return int(round(self.m + x_m * self.s)), int(round(self.hp - 1 - self.m - y_m * self.s))

    def field(self, values: np.ndarray) -> None:
        """Paint ``values (rows, cols)`` in [0, 1] (row 0 = y = 0) over the area."""
        rows, cols = values.shape
        img = colormap(values[::-1])
        ys = np.linspace(0, rows - 1, self.hp - 2 * self.m).round().astype(int)
        xs = np.linspace(0, cols - 1, self.wp - 2 * self.m).round().astype(int)
        self.rgb[self.m:self.hp - self.m, self.m:self.wp - self.m] = img[ys][:, xs]

    def dot(self, x_m: float, y_m: float, color: Color, r: int = 1) -> None:
        c, rr = self.px(x_m, y_m)
        self.rgb[max(rr - r, 0):max(rr + r + 1, 0), max(c - r, 0):max(c + r + 1, 0)] = color

    def line(self, a: Tuple[float, float], b: Tuple[float, float], color: Color, r: int = 1) -> None:
        (c0, r0), (c1, r1) = self.px(*a), self.px(*b)
        n = max(abs(c1 - c0), abs(r1 - r0), 1)
        for t in np.linspace(0.0, 1.0, n + 1):
            c, rr = int(round(c0 + t * (c1 - c0))), int(round(r0 + t * (r1 - r0)))
            self.rgb[max(rr - r, 0):max(rr + r + 1, 0), max(c - r, 0):max(c + r + 1, 0)] = color

    def ring(self, x_m: float, y_m: float, radius_m: float, color: Color, width_px: float = 1.5) -> None:
        cc, rc = self.px(x_m, y_m)
        rad = max(radius_m * self.s, 3.0)
        yy, xx = np.ogrid[:self.hp, :self.wp]
        d = np.sqrt((xx - cc) ** 2 + (yy - rc) ** 2)
        self.rgb[np.abs(d - rad) <= width_px] = color

    def cross(self, x_m: float, y_m: float, color: Color, size_px: int = 8) -> None:
        c, r = self.px(x_m, y_m)
        for k in range(-size_px, size_px + 1):
            for cc, rr in ((c + k, r + k), (c + k, r - k)):
                if 0 <= rr < self.hp and 0 <= cc < self.wp:
                    self.rgb[max(rr - 1, 0):rr + 2, max(cc - 1, 0):cc + 2] = color

    def square(self, x_m: float, y_m: float, color: Color, half_px: int = 5) -> None:
        c, r = self.px(x_m, y_m)
        self.rgb[max(r - half_px, 0):r + half_px + 1, max(c - half_px, 0):c + half_px + 1] = color


def mission_picture(area_m: Sequence[float], trajectory_xy: Sequence[Sequence[float]],
                    particles_xyq: Optional[np.ndarray] = None, weights: Optional[np.ndarray] = None,
                    estimate_xy: Optional[Sequence[float]] = None, std_xy_m: Optional[float] = None,
                    source_xy: Optional[Sequence[float]] = None, concentration=None, px_per_m: float = 60.0,
                    n_particle_dots: int = 600) -> np.ndarray:
    """The mission picture as an RGB array; ``concentration(x, y)`` (vectorised, mg/m^3) paints the plume."""
    cv = Canvas(area_m, px_per_m)
    if concentration is not None:
        n = 160
        xs = (np.arange(n) + 0.5) * cv.w_m / n
        ys = (np.arange(n) + 0.5) * cv.h_m / n
        gx, gy = np.meshgrid(xs, ys)
        c = np.asarray(concentration(gx, gy), float)
        top = np.nanmax(c) if np.isfinite(c).any() else 1.0
        cv.field(np.log1p(np.maximum(c, 0.0)) / math.log1p(max(top, 1e-9)))
    if particles_xyq is not None and len(particles_xyq):
        pts = np.asarray(particles_xyq, float)
        if weights is not None and len(pts) > n_particle_dots:
            w = np.asarray(weights, float)
            cdf = np.cumsum(w / w.sum())
            u = (np.arange(n_particle_dots) + 0.5) / n_particle_dots
            pts = pts[np.minimum(np.searchsorted(cdf, u), len(pts) - 1)]
        for p in pts:
            cv.dot(p[0], p[1], WHITE, 0)
    traj = [tuple(map(float, p[:2])) for p in trajectory_xy]
    for a, b in zip(traj, traj[1:]):
        cv.line(a, b, ORANGE, 1)
    for p in traj:
        cv.dot(p[0], p[1], ORANGE, 2)
    if traj:
        cv.square(traj[0][0], traj[0][1], CYAN)
    if source_xy is not None:
        cv.ring(source_xy[0], source_xy[1], 0.15, GREEN, 2.0)
    if estimate_xy is not None:
        cv.cross(estimate_xy[0], estimate_xy[1], MAGENTA)
        if std_xy_m is not None and math.isfinite(std_xy_m):
            cv.ring(estimate_xy[0], estimate_xy[1], std_xy_m, MAGENTA, 1.0)
    return cv.rgb


def read_png_size(data: bytes) -> Tuple[int, int]:
    """(width, height) from a PNG's IHDR (for tests and checks)."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)
