"""Locomotion control: gait, state estimation, convex MPC, swing legs, whole-body control.

Nothing here imports a simulator or reads the wall clock; time is passed in.
"""
