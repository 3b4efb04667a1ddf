"""Checked-in artifacts written by `wmr-codegen generate`; do not edit."""
