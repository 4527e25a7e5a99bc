"""AgileX Limo base over its 460800-baud serial link: pure codecs (``protocol``), the driver (``driver``)."""

from __future__ import annotations

from drivers.limo.driver import LimoBase, LimoImu, LimoLinkStats, LimoOdometry

__all__ = ["LimoBase", "LimoImu", "LimoLinkStats", "LimoOdometry"]
