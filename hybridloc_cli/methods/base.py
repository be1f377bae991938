"""The localizer interface shared by every method, and what a method is given to work with."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..config import RunConfig
from ..sensors import LidarProfile
from ..types import Estimate, Frame

#: ``Estimate.extra`` key: seconds of work a method reused from another method in the same frame (the runner
#: adds it to the method's wall time so that runtimes compare methods, not the order they ran in)
REUSED_KEY = "_reused_s"


@dataclass(frozen=True)
class MethodContext:
    """The per-run inputs of a localizer.

    ``map``: the building map (``maps.BuildingMap``) with facade bounds set, or None; ``occupancy``: an
    occupancy grid for indoor runs, or None; ``landmarks``: indoor landmark map, or None; ``sensor``: the
    LiDAR profile with its error bounds; ``provides``: what the dataset offers (see ``datasets.base``).
    """

    config: RunConfig
    sensor: LidarProfile
    crs: str
    provides: frozenset[str]
    map: Any = None
    occupancy: Any = None
    landmarks: Any = None
    extra: dict[str, Any] = field(default_factory=dict)


class Localizer(abc.ABC):
    """One method, run frame by frame.

    Subclasses set ``name``, ``requires`` (inputs the dataset/context must provide: ``scan``, ``prior``,
    ``odometry``, ``map``, ``occupancy``, ``camera`` …), ``stages`` (names of the ``t_<stage>_s`` columns they
    time) and ``stateful`` (a filter whose output depends on earlier frames; on ``--resume`` the runner
    replays the finished frames through it without writing them) and ``writes_sets`` (the runner writes the
    estimates' ``components`` to ``<method>/sets.csv``).
    """

    name: ClassVar[str] = "abstract"
    requires: ClassVar[frozenset[str]] = frozenset({"scan"})
    stages: ClassVar[tuple[str, ...]] = ()
    extra_columns: ClassVar[tuple[str, ...]] = ()
    stateful: ClassVar[bool] = False
    #: the method yields several disjoint sets per frame (``Estimate.components``), written to ``sets.csv``
    writes_sets: ClassVar[bool] = False

    def __init__(self, ctx: MethodContext, rng: np.random.Generator) -> None:
        self.ctx = ctx
        self.rng = rng

    @classmethod
    def applicable(cls, ctx: MethodContext) -> bool:
        """True when the context provides everything the method requires."""
        have = set(ctx.provides)
        if ctx.map is not None:
            have.add("map")
        if ctx.occupancy is not None:
            have.add("occupancy")
        if ctx.landmarks is not None:
            have.add("landmarks")
        return cls.requires <= have

    @abc.abstractmethod
    def process(self, frame: Frame) -> Estimate:
        """Localize in one frame. May raise; the runner records the frame as ``failed`` and goes on."""
