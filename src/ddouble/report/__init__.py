"""Plots and reports of runs (they plot; they compute nothing they do not plot)."""
