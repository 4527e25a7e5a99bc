"""Robot abstraction layer: one Protocol per role (drivers.interfaces) and real drivers that speak the real wire
protocols (drivers.limo, drivers.scd30, drivers.zenoh_pose). Never imports sim or mission."""
