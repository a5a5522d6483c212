"""testbed package: the full-body biped validation of the Freedman bound.

``classify_bound(bound, failures, trials, level=0.95)`` (testbed.stats.verdict) is importable from
here.
"""

from testbed.stats.verdict import classify_bound  # noqa: F401
