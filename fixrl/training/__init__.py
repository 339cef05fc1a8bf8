"""One training run: the env with its reward, run state, checkpoints, logs, the
learning curve, the run folder, provenance and policy files."""
