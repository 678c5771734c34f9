"""The motion data model and its I/O: the t2m skeleton, BVH files, retargeting onto the skeleton,
the HumanML3D features, foot locking. Plain numpy and torch functions of motions; no model."""
