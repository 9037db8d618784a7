"""Analytic policies: the nominal IET consensus controller and the CBF-QP expert."""

from auv_marl.policies.expert import ExpertPolicy
from auv_marl.policies.nominal import PAPER_GAIN, NominalIETPolicy, iet_consensus_control

__all__ = ["PAPER_GAIN", "ExpertPolicy", "NominalIETPolicy", "iet_consensus_control"]
