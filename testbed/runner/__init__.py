"""Running trials: the process pool, the Ray backend, the run folder on disk, atomic writes, the CLI
checks."""
