"""Statistics: the Freedman bound and its delta/sigma, estimates, binomial intervals, the audit, the certificate,
verdicts, confidence sequences, competing risks."""
