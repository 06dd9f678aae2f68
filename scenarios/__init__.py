"""tracksynth.scenarios: built-in scenarios, the command line, statistics and reports."""

from .stats import StatsError, TestResult, covariance_lrt, hotelling_t2, mean_covariance_lrt, rms_percent_difference

__all__ = ["StatsError", "TestResult", "covariance_lrt", "hotelling_t2", "mean_covariance_lrt",
           "rms_percent_difference"]
