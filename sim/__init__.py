"""The plant: kinematics, motors, disturbances, and the offline closed loop."""
