"""The damper model: the catalogue of physical effects and the composite model that runs them
around the Spencer kernel."""

#: joins an effect (or, in a fit, the block states) and one of its parameters in a flat name:
#: `free_play__gap_m`
SEP = "__"
