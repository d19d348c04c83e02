"""Guideway scenario files shipped with the package (see maglev_control.guideway.scenario)."""
