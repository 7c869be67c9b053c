"""Guidance: the references a scenario asks the cascade to track."""

from fcservice.guidance.references import hold_reference, reference_at

__all__ = ["reference_at", "hold_reference"]
