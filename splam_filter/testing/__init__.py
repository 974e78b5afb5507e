"""Testing support: the generator contract checker and small fakes (named Fake...)."""

from splam_filter.testing.contract import ContractLimits, ContractReport, check_generator, check_trajectory

__all__ = ["ContractLimits", "ContractReport", "check_generator", "check_trajectory"]
