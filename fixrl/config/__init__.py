"""The learner's options: ``LearnerConfig``, its presets and checks, and the one
migration of configs saved by earlier releases."""
