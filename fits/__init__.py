"""Damper models, signal conditioning, fitting and diagnosis. Never imports Qt."""
