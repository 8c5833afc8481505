"""Demonstration files and converters of published data."""
