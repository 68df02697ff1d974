"""Figures: the paper-style comparison plots and the diagnosis report (matplotlib)."""
