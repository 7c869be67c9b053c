"""Guidance: the references a scenario asks the cascade to track."""

from fcservice.guidance.references import hold_reference, reference_at, reference_series

__all__ = ["reference_at", "reference_series", "hold_reference"]
