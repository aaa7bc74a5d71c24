"""Shared, ROS-free helpers of the quad_sosm suite: typed, validated parameter sets and params files.

Nothing here knows about frames, quaternions or the controller: the plant and the controller keep
their own conventions on purpose (a sign error shared by both would cancel out and go unseen).
"""
