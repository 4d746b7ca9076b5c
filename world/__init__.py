"""The simulator: physics, targets and every UAV's sensors and actuators (stands in for Player/Stage)."""
