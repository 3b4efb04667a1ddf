"""Processor in the loop: the float32 controller (and the estimator firmware) on an emulated Cortex-M4F."""

# The manifest kind of a directory `wmr-codegen pil` writes (fsutil.check_output_dir).
PIL_KIND = "pil"
