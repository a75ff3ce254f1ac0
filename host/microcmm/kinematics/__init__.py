"""Kinematics of the tetrahedron: pivots, rigid constraints, DPKM, IPKM, reference motor, limits."""
