"""Bone rotations from fused joints, for avatars and animation tools.

- :mod:`.rig`: each skeleton's bones, rest pose, twist sources and Unity humanoid bones;
- :mod:`.rotations`: the solve (positions to rotations) and forward kinematics;
- :mod:`.rest`: the rest skeleton, typical or learned from a person's motion.
"""
