"""Network emulation in simulation time: schedules (pure) and the Zenoh relay."""
