"""Processor in the loop: the float32 controller on an emulated Cortex-M4F (QEMU mps2-an386)."""
