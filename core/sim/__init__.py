"""Sensor simulation: a truth clip → what the WIMU network would deliver."""
