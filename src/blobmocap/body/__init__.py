"""The 14-part, 23-DOF body model (METHOD.md §5), BVH reading and writing, IK."""
