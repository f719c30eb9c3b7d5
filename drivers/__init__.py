"""Hardware behind interfaces: one interface per device family (see drivers.base)."""
