"""Estimating the model from a session: data preparation, the parameterisation, start values,
the optimiser, metrics, the fit result and its file."""
