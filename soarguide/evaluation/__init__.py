"""Accuracy you can measure: data sets, the paper's metrics, reports, calibration."""
