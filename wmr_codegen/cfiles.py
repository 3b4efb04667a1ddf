"""File names of the C export, shared by the exporter (cexport) and the compiler (cbuild).

A module of its own so that cbuild (the standard library, numpy and ctypes) need not
import cexport, and with it CasADi and the controller, for a file name.
"""
from __future__ import annotations

# CasADi's code of `wmr_step`, one file per precision.
SOURCES = {"double": "wmr_step_double.c", "float": "wmr_step_float.c"}
# CasADi's code of the estimator firmware's two kernels (predict, correct), one file per precision.
ESTIMATOR_SOURCES = {"double": "wmr_est_double.c", "float": "wmr_est_float.c"}
