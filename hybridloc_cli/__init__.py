"""hybridloc: localization in building maps, evaluated frame by frame.

Guaranteed interval pose sets (line selection → interval Hough → orientation contraction → minimal
position polygon), bounded Levenberg–Marquardt inside them, and the probabilistic baselines (MCL, feature
EKF, AMCL, IAMCL), all on the same data, with tables that mirror the papers.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hybridloc")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
