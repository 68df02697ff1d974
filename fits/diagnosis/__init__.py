"""Which physical effect is the model missing: residual views, the ranking of catalogue
effects, the sparse-regression hint, and the diagnosed model as a fit."""
