"""The estimators derived by the toolchain (issue 14, item 2): see filter.py and derive/estimator.py."""
from wmr_codegen.estimator.filter import Estimator, Run, encoder_sigma, fix_covariance
from wmr_codegen.estimator.functions import EstimatorFunctions, load_functions

__all__ = ["Estimator", "EstimatorFunctions", "Run", "encoder_sigma", "fix_covariance", "load_functions"]
