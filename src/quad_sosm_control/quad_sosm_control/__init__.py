"""Quaternion second-order sliding-mode (SOSM) position-attitude controller.

Core modules (no ROS imports): ``quaternion`` (algebra), ``frames`` (the only ENU/FLU <-> NED/FRD
conversions), ``gains`` (validated gain set), ``sosm`` (the paper's control law, eqs. 7-20, 38, 44),
``references`` (reference signals the law tracks). The ROS node, when present, is ``controller_node``.
"""
