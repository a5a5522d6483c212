"""Statistics: the Freedman bound and its delta/sigma, estimates, binomial intervals, the audit, the
certificate, verdicts, confidence sequences, competing risks."""

# confidence level of every interval and one-sided bound (the default of every function here)
LEVEL = 0.95
