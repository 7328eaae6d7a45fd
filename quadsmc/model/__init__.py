"""The vehicle model: parameters, the SPEC §2 plant, integrators, allocation."""
