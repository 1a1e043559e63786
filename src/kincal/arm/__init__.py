"""Calibrating your own arm: the workflow and its report, campaign planning, compensation."""
