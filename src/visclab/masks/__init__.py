"""Fluid masks: segmenting camera frames, and measuring the free surface of a mask sequence.

A library under the stages that need it: processing builds datasets with it, QA checks
that the fluid is visible, the simulated lab calibrates its sloshing against it.
"""
