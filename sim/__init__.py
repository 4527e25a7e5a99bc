"""Simulation: the plume world, a simulated clock and driver pair, and device emulators that speak the real wire
protocols on pseudo-terminals / loopback. Imports fieldste and drivers, never mission."""
