"""Quadrotor simulator.

Core modules (no ROS imports, and nothing from the controller package: the plant keeps its own
frames and rotation code so that a sign error cannot be shared with the controller and cancel out):
``vehicle`` (validated physical parameters), ``rigid_body`` (eqs. 1-3 and 6, RK4, ground contact).
"""
