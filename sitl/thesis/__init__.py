"""Reproduction of the thesis' academic examples (chapters 3 and 4): runs, figures, summary."""
