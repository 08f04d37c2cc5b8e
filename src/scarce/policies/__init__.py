"""Policy classes: reactive policies and finite-state controllers."""

from scarce.policies.fsc import FiniteStateController, MemoryMode, ReactivePolicy, parse_policy

__all__ = ["FiniteStateController", "MemoryMode", "ReactivePolicy", "parse_policy"]
