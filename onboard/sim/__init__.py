"""The simulated vehicle: its world and flight (truth), and an autopilot that speaks MAVLink."""
