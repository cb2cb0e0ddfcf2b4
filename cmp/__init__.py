"""CMP: Compliant Movement Primitives, after Petric, Ude & Ijspeert (2014).

A pure library (numpy + Pinocchio): kernels, recursive regression, periodic DMP, torque
primitives, a Pinocchio planar arm, the controller of Eq. (8), wall contact, the learning loop
and the paper's experiments.
"""

__version__ = "0.1.0"
