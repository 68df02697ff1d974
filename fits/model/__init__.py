"""The damper model: the catalogue of physical effects and the composite model that runs them
around the Spencer kernel."""
