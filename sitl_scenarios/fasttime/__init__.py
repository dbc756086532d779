"""Fast-time simulation: the autonomy and ground cores over modelled links and vehicles on a simulated clock."""
