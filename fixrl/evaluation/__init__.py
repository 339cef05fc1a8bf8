"""Algorithm 2: greedy test episodes, their statistics (Table II, Fig. 9), the
episodes split among worker processes, greedy evaluation during training, video."""
