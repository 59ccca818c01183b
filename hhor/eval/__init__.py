"""Metrics, each defined once with its formula and checked in tests against an independent computation."""
