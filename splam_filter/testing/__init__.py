"""Testing support: the generator contract checker and small fakes (named Fake...)."""

from splam_filter.testing.contract import (
    ContractLimits,
    ContractReport,
    check_commitment,
    check_generator,
    check_stack_orders,
    check_trajectory,
    committing_decision,
    stack_orders,
)

__all__ = ["ContractLimits", "ContractReport", "check_commitment", "check_generator", "check_stack_orders",
           "check_trajectory", "committing_decision", "stack_orders"]
