"""safenav_artifact: what makes the rooms and recipes a reproducibility artifact.

Importing it pins the float kernels (`numerics.pin_numerics`) before numpy or torch load, so
that every entry point and worker computes the same bits on any x86-64 CPU with AVX2.
"""

from .numerics import pin_numerics

pin_numerics()
