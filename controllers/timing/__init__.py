"""Timing-aware DTCBF (docs/timing-aware.md): the exact timed HLIP step map (`step_map`), what the
step model averages over and ``h_hat`` (`expectation`), the joint footstep and step-time filter
(`filter`), the decision at the sampling instant (`commit`) and the walking controller that takes
it (`walking`)."""
