"""Timing-aware DTCBF (docs/timing-aware.md): the exact timed HLIP step map (`step_map`), what the
step model averages over and ``h_hat`` (`expectation`), and the joint footstep and step-time filter
(`filter`)."""
