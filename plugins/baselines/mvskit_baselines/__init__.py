"""Baseline components for mvskit."""
