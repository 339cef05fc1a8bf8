"""Experiments over many runs: the noise ablation's cases and sweep, and their
reports (Table II, Figs. 8-9, the impulse study, detection statistics)."""
