"""A network's properties over realizable states: draw the states, judge them, certify the first of them.

The one sequence that `artifact verify --states realizable` and the pipeline's states step both run:
`draw` takes the properties' preconditions through one seeded stream of states (`realizable`), and
`measure` gives per property the violation rates over those states and the certified radii around the
first `certify_states` of them (`certify`). The callers only choose what they keep of the answers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .certify import CertifyConfig, certificate_summary, certify
from .network import Network
from .properties import Property
from .realizable import (
    Precondition,
    Progress,
    SampleConfig,
    StateSampler,
    StateSet,
    realizable_rates,
    sample_states,
)


def draw(properties: Sequence[Property], sampler: StateSampler, config: SampleConfig,
         progress: Progress | None = None) -> StateSet:
    """The realizable states of each property (by meaning), drawn in the sampler's rooms for its preset."""
    pres = [Precondition.of(p, sampler.preset) for p in properties]
    return sample_states(sampler, pres, config, progress=progress)


@dataclass(frozen=True)
class OverStates:
    """One property's answers over its realizable states."""

    rates: dict[str, Any]
    """`realizable.realizable_rates`'s row: the total and per-room rates."""
    certificates: dict[str, Any] | None
    """`certify.certificate_summary` of the first states (None when none were certified)."""
    certify_seconds: float


def measure(net: Network, state_set: StateSet, confidence: float, certify_states: int | None,
            certify_config: CertifyConfig | None = None, progress: Progress | None = None) -> list[OverStates]:
    """Per property of the state set: its rates, and the certificates of its first `certify_states` states
    (None: no certificates)."""
    certify_config = certify_config if certify_config is not None else CertifyConfig()
    rates = realizable_rates(net, state_set, confidence)
    out = []
    for i, (ps, rate) in enumerate(zip(state_set.per_property, rates, strict=True)):
        summary, seconds = None, 0.0
        if certify_states is not None:
            cert = certify(net, ps.pre.compiled, ps.states.obs[:certify_states], certify_config)
            summary, seconds = certificate_summary(cert, confidence), cert.seconds
        out.append(OverStates(rate, summary, seconds))
        if progress is not None:
            progress(i + 1, len(rates))
    return out
