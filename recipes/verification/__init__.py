"""Formal verification of the navigation policies against the paper's behavioural properties.

Three answers per property, from the cheapest to the most conservative:

- `violation_rate(s)`: Monte-Carlo estimate with an exact (Clopper-Pearson) interval;
- `certified_bracket`: sound bounds [L, U] from batched interval / CROWN bounds and
  branch and bound, anytime under a time budget;
- `prove_violation_rate`: the original ProVe tool's semantics (semi-formal sampling and
  rounding, not sound), for comparison with the paper's Table 2.

Properties are written by meaning (properties/theta.toml), compiled for a preset's
sensor layout and action table (`compile_property`), and read / written as VNN-LIB.
"""

from .bounds import METHODS, output_bounds, spec_bounds
from .bracket import Bracket, BracketConfig, certified_bracket
from .errors import VerificationInputError
from .estimate import (
    Estimate,
    EstimateConfig,
    clopper_pearson,
    sample_count,
    sample_violations,
    violation_rate,
    violation_rates,
)
from .network import Network, from_torch, load_network, load_onnx, to_onnx
from .properties import DEFAULT_FILE, Property, Sector, compile_properties, compile_property, load_properties
from .prove_mode import ProveConfig, ProveResult, prove_violation_rate
from .spec import CompiledProperty, GeneralProperty, Problem, UnsafeRegion, check_dimensions
from .vnnlib import read_vnnlib, write_vnnlib

__all__ = [
    "DEFAULT_FILE", "METHODS", "Bracket", "BracketConfig", "CompiledProperty", "Estimate", "EstimateConfig",
    "GeneralProperty", "Network", "Problem", "Property", "ProveConfig", "ProveResult", "Sector", "UnsafeRegion",
    "VerificationInputError", "certified_bracket", "check_dimensions", "clopper_pearson", "compile_properties",
    "compile_property", "from_torch", "load_network", "load_onnx", "load_properties", "output_bounds",
    "prove_violation_rate", "read_vnnlib", "sample_count", "sample_violations", "spec_bounds", "to_onnx",
    "violation_rate", "violation_rates", "write_vnnlib",
]
