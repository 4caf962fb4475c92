"""navd for a fleet: Zenoh configuration, the fleet router with its per-car cache, the fleet view and simulator."""
