"""Adapters that fly this library's laws in other simulators (each an optional extra)."""
