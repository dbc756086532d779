"""Models: the double-integrator vehicle, relative formation dynamics, formation geometry."""
