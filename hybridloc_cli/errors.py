"""Errors hybridloc raises on bad input.

Every error carries one line that names the file, element or option at fault and what was expected. The CLI
turns any :class:`HybridlocError` into ``Error: <message>`` and exit code 1 without a traceback (``--debug``
shows it).
"""

from __future__ import annotations


class HybridlocError(Exception):
    """Base class of every error hybridloc reports to the user as one line."""


class ConfigError(HybridlocError):
    """A configuration file or option has a bad value."""


class MapFormatError(HybridlocError):
    """A map file (OSM, CityGML, occupancy grid, landmark file) cannot be read as expected."""


class DatasetError(HybridlocError):
    """A dataset directory or file has an unknown layout or bad content."""


class PriorError(HybridlocError):
    """A priors file has a missing column, a bad value, or does not match the dataset."""


class ResultsError(HybridlocError):
    """A results directory cannot be read or resumed."""
