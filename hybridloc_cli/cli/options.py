"""Shared click options and parameter types."""

from __future__ import annotations

import logging
import math

import click


def verbosity_to_level(verbose: int, quiet: int) -> int:
    return max(logging.DEBUG, min(logging.ERROR, logging.WARNING - 10 * verbose + 10 * quiet))


class FrameRange(click.ParamType):
    """``START:STOP`` (STOP exclusive, either may be omitted) or a single frame ``N``."""

    name = "START:STOP"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        text = str(value).strip()
        try:
            if ":" in text:
                a, b = text.split(":", 1)
                start = int(a) if a.strip() else 0
                stop = int(b) if b.strip() else None
            else:
                start = int(text)
                stop = start + 1
        except ValueError:
            self.fail(f"expected START:STOP with integers, got {value!r}", param, ctx)
        if start < 0 or (stop is not None and stop <= start):
            self.fail(f"expected 0 ≤ START < STOP, got {value!r}", param, ctx)
        return (start, stop)


FRAME_RANGE = FrameRange()


class MethodList(click.ParamType):
    """Comma-separated method names, or ``all``."""

    name = "METHODS"

    def convert(self, value, param, ctx):
        if isinstance(value, list):
            return value
        from ..methods import METHODS

        names = [v.strip() for v in str(value).split(",") if v.strip()]
        if not names:
            self.fail("expected at least one method name", param, ctx)
        for n in names:
            if n != "all" and n not in METHODS:
                self.fail(f"unknown method {n!r}; expected 'all' or some of: {', '.join(METHODS)}", param, ctx)
        return names


METHOD_LIST = MethodList()


class OdometryBoundsType(click.ParamType):
    """``FRAC,M,DEG``: odometry error bounds per step (DESIGN §2): translation ≤ M + FRAC·step per axis, yaw
    ≤ DEG; three finite numbers ≥ 0, FRAC < 0.7071."""

    name = "FRAC,M,DEG"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            frac, m, deg = (float(v) for v in str(value).split(","))
        except ValueError:
            self.fail(f"expected FRAC,M,DEG (three numbers, e.g. 0.02,0.02,0.1), got {value!r}", param, ctx)
        vals = (frac, m, deg)
        if not all(math.isfinite(v) and v >= 0 for v in vals):
            self.fail(f"expected three finite numbers ≥ 0, got {value!r}", param, ctx)
        if frac >= 0.7071:
            self.fail(f"expected FRAC < 0.7071 (a share of the step length), got {frac}", param, ctx)
        return vals


ODOMETRY_BOUNDS = OdometryBoundsType()


def _topics(ctx, param, value):
    """``--topics lidar=/x,odom=/y,gnss=/z`` → {"lidar": "/x", …} (None when not given)."""
    if value is None:
        return None
    from ..datasets.rosbag import parse_topics
    from ..errors import ConfigError

    try:
        return parse_topics(value)
    except ConfigError as exc:
        raise click.BadParameter(str(exc).split(": ", 1)[-1], ctx=ctx, param=param) from None


TOPICS = _topics


def progress_enabled(ctx: click.Context) -> bool:
    import sys

    obj = ctx.find_root().obj or {}
    return not obj.get("quiet", False) and sys.stderr.isatty()
