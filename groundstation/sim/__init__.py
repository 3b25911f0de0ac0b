"""Simulation: plants (planar, 3D Crazyflie), on-board firmware-like loops, closed-loop runs."""
