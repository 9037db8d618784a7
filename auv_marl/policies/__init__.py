"""Analytic policies: the nominal IET consensus controller, the CBF-QP expert, and IET
consensus with artificial potential fields (the classical alternative)."""

from auv_marl.policies.expert import PREDICTIVE_MARGIN, ExpertPolicy
from auv_marl.policies.nominal import PAPER_GAIN, NominalIETPolicy, iet_consensus_control
from auv_marl.policies.potential_field import PotentialFieldPolicy

__all__ = [
    "PAPER_GAIN",
    "PREDICTIVE_MARGIN",
    "ExpertPolicy",
    "NominalIETPolicy",
    "PotentialFieldPolicy",
    "iet_consensus_control",
]
