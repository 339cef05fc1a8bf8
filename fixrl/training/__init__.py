"""Code shared by the recipes: replay buffer, checkpoints, evaluation, updates."""
