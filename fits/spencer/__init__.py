"""The Spencer (modified Bouc-Wen) model: typed SI parameters, the compiled integrator, its
plain-scipy reference, and the numba cache guard."""
