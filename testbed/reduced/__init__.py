"""The reduced-order (HLIP) model: the Monte-Carlo simulation, disturbance laws, known-truth
processes."""
