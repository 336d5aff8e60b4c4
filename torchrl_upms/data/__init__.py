"""A run's data in and out: its saved settings and its learner, rebuilt without user code."""
