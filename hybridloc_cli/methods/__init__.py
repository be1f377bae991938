"""Localization methods and their registry (DESIGN §1).

``METHODS`` maps each method name to its :class:`~hybridloc_cli.methods.base.Localizer` class. A new method
is one module and one line here.
"""

from __future__ import annotations

from .amcl import AMCLLocalizer
from .base import Localizer, MethodContext
from .ekf import EKFLocalizer
from .hybrid.global_search import HybridGlobalLocalizer
from .hybrid.localizer import HybridLocalizer, UnboundedLocalizer
from .hybrid.track import HybridTrackLocalizer
from .iamcl import IAMCLLocalizer
from .mcl import MCLLocalizer
from .prior import PriorLocalizer

METHODS: dict[str, type[Localizer]] = {
    "hybrid": HybridLocalizer,
    "unbounded": UnboundedLocalizer,
    "hybrid-track": HybridTrackLocalizer,
    "hybrid-global": HybridGlobalLocalizer,
    "prior": PriorLocalizer,
    "mcl": MCLLocalizer,
    "ekf": EKFLocalizer,
    "amcl": AMCLLocalizer,
    "iamcl": IAMCLLocalizer,
}

__all__ = ["METHODS", "Localizer", "MethodContext"]
