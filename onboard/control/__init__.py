"""Safe-mode control: the LQR reference generator, the MPC tracker, its constraints, the flight controller."""
