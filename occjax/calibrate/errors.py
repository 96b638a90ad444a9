"""Errors of the calibration stage."""


class CalibrationError(ValueError):
    """A capture set or input cannot give the requested calibration; the message says why and
    what to capture instead."""
